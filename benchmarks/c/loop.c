/* The machine's floor for benchmarks/bench_runner.py: a minimal periodic loop on an absolute
 * deadline grid, clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME), with the same bookkeeping as
 * airspring_rt.app.rt.RealtimeRunner (next += period; a wake-up a whole period or more late skips
 * the missed deadlines, counts them, and records only the residual lateness) and the same 1 ns
 * timer slack that prepare_realtime() sets.
 *
 *   loop PERIOD_NS DURATION_S PRIORITY OUT_FILE
 *
 * PRIORITY > 0 asks for SCHED_FIFO at that priority. OUT_FILE receives one int64 residual
 * lateness (ns) per cycle; stdout one JSON line: cycles, missed_periods, overruns,
 * max_raw_late_ns, sched_fifo, slack_ok. The run always ends after DURATION_S.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <time.h>

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: %s PERIOD_NS DURATION_S PRIORITY OUT_FILE\n", argv[0]);
        return 2;
    }
    const int64_t period = atoll(argv[1]);
    const double duration_s = atof(argv[2]);
    const int priority = atoi(argv[3]);
    const int64_t n_max = (int64_t)(duration_s * 1e9 / (double)period) + 16;
    int64_t *late_buf = calloc((size_t)n_max, sizeof *late_buf);
    if (late_buf == NULL || period <= 0) return 2;
    for (int64_t i = 0; i < n_max; i++) late_buf[i] = 0; /* touch the pages before the loop */

    int slack_ok = prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL) == 0;
    int fifo = 0;
    if (priority > 0) {
        struct sched_param sp = {.sched_priority = priority};
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0) fifo = 1;
        else fprintf(stderr, "SCHED_FIFO %d: %s\n", priority, strerror(errno));
    }

    int64_t cycles = 0, missed = 0, overruns = 0, max_raw = 0;
    int64_t deadline = now_ns();
    const int64_t t_end = deadline + (int64_t)(duration_s * 1e9);
    while (now_ns() < t_end && cycles < n_max) {
        struct timespec ts = {.tv_sec = deadline / 1000000000LL,
                              .tv_nsec = deadline % 1000000000LL};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {}
        int64_t late = now_ns() - deadline;
        if (late > max_raw) max_raw = late;
        if (late >= period) {
            int64_t skipped = late / period;
            missed += skipped;
            overruns += 1;
            deadline += skipped * period;
            late -= skipped * period;
        }
        late_buf[cycles++] = late > 0 ? late : 0;
        deadline += period;
    }

    FILE *f = fopen(argv[4], "wb");
    if (f == NULL || fwrite(late_buf, sizeof *late_buf, (size_t)cycles, f) != (size_t)cycles) {
        perror(argv[4]);
        return 1;
    }
    fclose(f);
    printf("{\"cycles\": %lld, \"missed_periods\": %lld, \"overruns\": %lld, "
           "\"max_raw_late_ns\": %lld, \"sched_fifo\": %s, \"slack_ok\": %s}\n",
           (long long)cycles, (long long)missed, (long long)overruns, (long long)max_raw,
           fifo ? "true" : "false", slack_ok ? "true" : "false");
    return 0;
}
