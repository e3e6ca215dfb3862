/* The C fast path of sim_plant.model.step_chunks and adc_boxcar.
 *
 * A transcription of the pure-Python code in sim_plant/model.py (which stays the reference
 * and the fallback): the same IEEE-754 double operations in the same order, so the results
 * are bit for bit those of the Python code. Python's ``x ** y`` on floats is pow(), math.sqrt
 * is sqrt(), math.exp is exp(), round() is round-half-even (nearbyint in the default rounding
 * mode). Built with -ffp-contract=off -fno-fast-math (setup.py): no FMA contraction, no
 * reassociation.
 *
 * Wherever the Python code would raise (a float division by zero, a negative base to **, an
 * overflowing ** or a subnormal result of it, math.sqrt of a negative number, round() of an
 * infinity or NaN) or would compute with something other than a float (an int weight, a
 * float subclass, a non-list sequence), and for the opt-in heat transfer, the functions return
 * None without touching their arguments, and the Python wrapper runs the Python code for the
 * whole call: the same result, or the same exception. stats() counts the calls and, by
 * reason, the fallbacks.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>

#define FB_OK 0
#define FB_ERROR (-1) /* a Python exception is set */
enum {
    FB_ARGS = 1,  /* chunk_s <= 0 or not finite, n_chunks < 1, wrong lengths, odd containers */
    FB_TYPES,     /* a field that is not a float (or a small int where that is the same) */
    FB_PARAMS,    /* a PlantParams field that is not a float */
    FB_HEAT,      /* heat transfer finite: _step_reference's path */
    FB_POW,       /* ** that Python would refuse (base <= 0, overflow, subnormal result) */
    FB_DIV,       /* a float division by zero (ZeroDivisionError) */
    FB_SQRT,      /* math.sqrt of a negative number (ValueError) */
    FB_STEPS,     /* a non-finite or huge sub-step count */
    FB_STATE,     /* K not finite and positive, t_ns out of 64-bit range */
    FB_ROUND,     /* round() of an infinity or NaN */
    FB_NREASONS
};
static const char *const fb_names[FB_NREASONS] = {
    "ok", "args", "types", "params", "heat", "pow", "div", "sqrt", "steps", "state", "round",
};
static unsigned long long n_step_calls, n_adc_calls, n_splits;
static unsigned long long n_step_fb[FB_NREASONS], n_adc_fb[FB_NREASONS];

#define DIV(out, num, den)          \
    do {                            \
        double den_ = (den);        \
        if (den_ == 0.0) return FB_DIV; \
        (out) = (num) / den_;       \
    } while (0)

/* x ** y for floats as Python computes it (float_pow), or FB_POW where Python raises or where
 * we do not follow it (base not finite and positive). */
static inline int py_pow(double b, double e, double *out) {
    if (!(b > 0.0) || !isfinite(b) || isinf(e)) return FB_POW;
    double r = pow(b, e);
    if (isinf(r) || (r != 0.0 && fabs(r) < DBL_MIN)) return FB_POW;
    *out = r;
    return FB_OK;
}

/* math.sqrt */
static inline int py_sqrt(double x, double *out) {
    if (x < 0.0) return FB_SQRT;
    *out = sqrt(x);
    return FB_OK;
}

/* ------------------------------------------------------------------------------------------
 * Parameters (cached for the last PlantParams seen; it is frozen) */

typedef struct {
    int ok;      /* every field a float: the step may run here */
    int adc_ok;  /* the ADC fields usable */
    double H, A_H, ell, V_H, A_W, v_min, gam, patm, g, lam;
    double s_stop, ms_stop, s_ramp, k_stop, c_stop, ramp, c_ramp;
    double b_n, psi_band, psi_band_rhs, b_v;
    double relief_crack_abs, relief_cap, relief_over, relief_rate;
    double max_step, w_full, floor_, tau, rate_lim;
    double db_half, hys_half, stick_half, slip_back, a_min, a_max;
    int ideal_positioner, linear_valve;
    double rangeability, bleed, cap, rated_abs, tau_th;
    /* ADC */
    double E_H, G_f, e_max, sd_e, sd_p, sd_s, lsb_e, lsb_p, lsb_s, top_e, top_p, top_s;
} Params;

static PyObject *cached_params = NULL;
static Params P;
static PyObject *state_cls = NULL;

#define LAMINAR_BAND 1e-3
#define END_OVERDRIVE 0.1

/* interned attribute names */
enum {
    A_design_height_m, A_effective_area_m2, A_area_slope_m, A_volume_design_m3,
    A_volume_slope_m2, A_sidewall_damping_n_s_per_m, A_gamma, A_atmospheric_pressure_abs_pa,
    A_gravity_m_s2, A_bleed_coefficient_m2_s, A_stop_travel_m, A_stop_stiffness_n_m,
    A_stop_damping_n_s_per_m, A_stop_damping_ramp_m, A_relief_setpoint_gauge_pa,
    A_relief_full_open_overpressure_pa, A_relief_capacity_kg_s, A_supply_pressure_rated_gauge_pa,
    A_valve_flow_capacity_kg_s, A_valve_critical_pressure_ratio, A_valve_actuator_time_constant_s,
    A_valve_actuator_rate_limit_per_s, A_valve_deadband, A_valve_hysteresis, A_valve_stiction,
    A_valve_slip_jump, A_max_step_s, A_weight_floor_n, A_heat_transfer_time_constant_s,
    A_nozzle_critical_pressure_ratio, A_orifice_psi_band, A_relief_rate_per_s,
    A_full_step_weight_n,
    /* ADC */
    A_pot_voltage_at_design_height_v, A_pot_gain_v_per_m, A_pot_supply_v, A_pot_noise_rms_v,
    A_spring_sensor_noise_rms_pa, A_supply_sensor_noise_rms_pa, A_pot_adc_full_scale_v,
    A_spring_sensor_range_gauge_pa, A_supply_sensor_range_gauge_pa,
    A_N_FLOAT_PARAMS,
    A_pot_adc_bits = A_N_FLOAT_PARAMS, A_spring_sensor_adc_bits, A_supply_sensor_adc_bits,
    A_valve, A_characteristic, A_rangeability,
    /* state */
    A_t_ns, A_height_m, A_velocity_m_s, A_pressure_abs_pa, A_air_mass_kg, A_valve_position,
    A_valve_actuator_position, A_weight_n, A_supply_pressure_gauge_pa,
    /* inputs */
    A_valve_command, A_bleed_open, A_excitation_force_n, A_weight_rate_n_s, A_weight_target_n,
    A_leak_coefficient_m2_s, A_relief_enabled, A_valve_stuck, A_supply_isolation_open,
    A_N
};
static const char *const attr_names[A_N] = {
    "design_height_m", "effective_area_m2", "area_slope_m", "volume_design_m3",
    "volume_slope_m2", "sidewall_damping_n_s_per_m", "gamma", "atmospheric_pressure_abs_pa",
    "gravity_m_s2", "bleed_coefficient_m2_s", "stop_travel_m", "stop_stiffness_n_m",
    "stop_damping_n_s_per_m", "stop_damping_ramp_m", "relief_setpoint_gauge_pa",
    "relief_full_open_overpressure_pa", "relief_capacity_kg_s", "supply_pressure_rated_gauge_pa",
    "valve_flow_capacity_kg_s", "valve_critical_pressure_ratio", "valve_actuator_time_constant_s",
    "valve_actuator_rate_limit_per_s", "valve_deadband", "valve_hysteresis", "valve_stiction",
    "valve_slip_jump", "max_step_s", "weight_floor_n", "heat_transfer_time_constant_s",
    "nozzle_critical_pressure_ratio", "orifice_psi_band", "relief_rate_per_s",
    "full_step_weight_n",
    "pot_voltage_at_design_height_v", "pot_gain_v_per_m", "pot_supply_v", "pot_noise_rms_v",
    "spring_sensor_noise_rms_pa", "supply_sensor_noise_rms_pa", "pot_adc_full_scale_v",
    "spring_sensor_range_gauge_pa", "supply_sensor_range_gauge_pa",
    "pot_adc_bits", "spring_sensor_adc_bits", "supply_sensor_adc_bits",
    "valve", "characteristic", "rangeability",
    "t_ns", "height_m", "velocity_m_s", "pressure_abs_pa", "air_mass_kg", "valve_position",
    "valve_actuator_position", "weight_n", "supply_pressure_gauge_pa",
    "valve_command", "bleed_open", "excitation_force_n", "weight_rate_n_s", "weight_target_n",
    "leak_coefficient_m2_s", "relief_enabled", "valve_stuck", "supply_isolation_open",
};
static PyObject *attr[A_N];

/* A float attribute: FB_OK with *out, FB_TYPES if it is not an exact float, FB_ERROR. */
static int get_float_exact(PyObject *obj, int name, double *out) {
    PyObject *o = PyObject_GetAttr(obj, attr[name]);
    if (o == NULL) return FB_ERROR;
    int rc = FB_OK;
    if (PyFloat_CheckExact(o)) *out = PyFloat_AS_DOUBLE(o);
    else rc = FB_TYPES;
    Py_DECREF(o);
    return rc;
}

/* A number that Python arithmetic treats as its double: an exact float, or an exact int of
 * magnitude <= 2**53 (converted exactly; comparisons with floats are then the same too). */
static int as_num(PyObject *o, double *out) {
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return FB_OK;
    }
    if (PyLong_CheckExact(o)) {
        int overflow = 0;
        long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
        if (v == -1 && PyErr_Occurred()) return FB_ERROR;
        if (overflow || v > (1LL << 53) || v < -(1LL << 53)) return FB_TYPES;
        *out = (double)v;
        return FB_OK;
    }
    return FB_TYPES;
}

static int get_num(PyObject *obj, int name, double *out) {
    PyObject *o = PyObject_GetAttr(obj, attr[name]);
    if (o == NULL) return FB_ERROR;
    int rc = as_num(o, out);
    Py_DECREF(o);
    return rc;
}

static int get_bool(PyObject *obj, int name, int *out) {
    PyObject *o = PyObject_GetAttr(obj, attr[name]);
    if (o == NULL) return FB_ERROR;
    int t = PyObject_IsTrue(o);
    Py_DECREF(o);
    if (t < 0) return FB_ERROR;
    *out = t;
    return FB_OK;
}

static int get_bits(PyObject *obj, int name, double *top) {
    PyObject *o = PyObject_GetAttr(obj, attr[name]);
    if (o == NULL) return FB_ERROR;
    int rc = FB_OK;
    if (PyLong_CheckExact(o)) {
        long b = PyLong_AsLong(o);
        if (b == -1 && PyErr_Occurred()) {
            PyErr_Clear();
            rc = FB_PARAMS;
        } else if (b < 0 || b > 52) {
            rc = FB_PARAMS;
        } else {
            *top = (double)((1LL << b) - 1);
        }
    } else {
        rc = FB_PARAMS;
    }
    Py_DECREF(o);
    return rc;
}

/* Fill P from params (the expressions of step_chunks / make_derivatives / adc_boxcar). */
static int load_params(PyObject *params) {
    if (params == cached_params) return FB_OK;
    double f[A_N_FLOAT_PARAMS];
    Params Q;
    memset(&Q, 0, sizeof Q);
    Q.ok = 1;
    for (int i = 0; i < A_N_FLOAT_PARAMS; i++) {
        int rc = get_float_exact(params, i, &f[i]);
        if (rc == FB_ERROR) return FB_ERROR;
        if (rc != FB_OK) {
            Q.ok = 0;
            f[i] = 0.0;
        }
    }
    Q.H = f[A_design_height_m];
    Q.A_H = f[A_effective_area_m2];
    Q.ell = f[A_area_slope_m];
    Q.V_H = f[A_volume_design_m3];
    Q.A_W = f[A_volume_slope_m2];
    Q.v_min = 1e-3 * Q.V_H;
    Q.gam = f[A_gamma];
    Q.patm = f[A_atmospheric_pressure_abs_pa];
    Q.g = f[A_gravity_m_s2];
    Q.lam = f[A_sidewall_damping_n_s_per_m];
    Q.s_stop = f[A_stop_travel_m];
    Q.ms_stop = -Q.s_stop;
    Q.ramp = f[A_stop_damping_ramp_m];
    Q.s_ramp = Q.s_stop + Q.ramp;
    Q.k_stop = f[A_stop_stiffness_n_m];
    Q.c_stop = f[A_stop_damping_n_s_per_m];
    if (Q.ramp > 0.0) Q.c_ramp = Q.c_stop / Q.ramp;
    else Q.c_ramp = 0.0;
    Q.b_n = f[A_nozzle_critical_pressure_ratio];
    Q.psi_band = f[A_orifice_psi_band];
    Q.b_v = f[A_valve_critical_pressure_ratio];
    Q.relief_crack_abs = f[A_relief_setpoint_gauge_pa] + Q.patm;
    Q.relief_cap = f[A_relief_capacity_kg_s];
    Q.relief_over = f[A_relief_full_open_overpressure_pa];
    Q.relief_rate = f[A_relief_rate_per_s];
    Q.max_step = f[A_max_step_s];
    Q.w_full = f[A_full_step_weight_n];
    Q.floor_ = f[A_weight_floor_n];
    Q.tau = f[A_valve_actuator_time_constant_s];
    Q.rate_lim = f[A_valve_actuator_rate_limit_per_s];
    Q.db_half = 0.5 * f[A_valve_deadband];
    Q.hys_half = 0.5 * f[A_valve_hysteresis];
    Q.stick_half = 0.5 * f[A_valve_stiction];
    Q.slip_back = 0.5 * (f[A_valve_stiction] - f[A_valve_slip_jump]);
    Q.ideal_positioner = Q.db_half == 0.0 && Q.hys_half == 0.0 && Q.stick_half == 0.0;
    Q.a_min = -Q.hys_half;
    Q.a_max = 1.0 + Q.hys_half;
    Q.bleed = f[A_bleed_coefficient_m2_s];
    Q.cap = f[A_valve_flow_capacity_kg_s];
    Q.rated_abs = f[A_supply_pressure_rated_gauge_pa] + Q.patm; /* the property */
    Q.tau_th = f[A_heat_transfer_time_constant_s];
    /* make_derivatives recomputes psi_band with _psi_at_band_edge(b_n): the same function of
     * the same b_n as PlantParams.orifice_psi_band, but computed here to be independent of it */
    {
        double z = (1.0 - LAMINAR_BAND - Q.b_n) / (1.0 - Q.b_n);
        Q.psi_band_rhs = sqrt(1.0 - z * z);
        if (!(1.0 - Q.b_n != 0.0) || !(1.0 - z * z >= 0.0)) Q.ok = 0;
    }
    /* the valve characteristic, from params.valve (what characteristic_fraction reads) */
    {
        PyObject *valve = PyObject_GetAttr(params, attr[A_valve]);
        if (valve == NULL) return FB_ERROR;
        PyObject *ch = PyObject_GetAttr(valve, attr[A_characteristic]);
        if (ch == NULL) {
            Py_DECREF(valve);
            return FB_ERROR;
        }
        if (PyUnicode_Check(ch)) Q.linear_valve = PyUnicode_CompareWithASCIIString(ch, "linear") == 0;
        else Q.ok = 0;
        Py_DECREF(ch);
        int rc = get_float_exact(valve, A_rangeability, &Q.rangeability);
        Py_DECREF(valve);
        if (rc == FB_ERROR) return FB_ERROR;
        if (rc != FB_OK) Q.ok = 0;
    }
    /* ADC */
    Q.adc_ok = Q.ok;
    Q.E_H = f[A_pot_voltage_at_design_height_v];
    Q.G_f = f[A_pot_gain_v_per_m];
    Q.e_max = f[A_pot_supply_v];
    Q.sd_e = f[A_pot_noise_rms_v];
    Q.sd_p = f[A_spring_sensor_noise_rms_pa];
    Q.sd_s = f[A_supply_sensor_noise_rms_pa];
    {
        int r1 = get_bits(params, A_pot_adc_bits, &Q.top_e);
        int r2 = r1 == FB_ERROR ? r1 : get_bits(params, A_spring_sensor_adc_bits, &Q.top_p);
        int r3 = r2 == FB_ERROR ? r2 : get_bits(params, A_supply_sensor_adc_bits, &Q.top_s);
        if (r3 == FB_ERROR) return FB_ERROR;
        if (r1 != FB_OK || r2 != FB_OK || r3 != FB_OK) Q.adc_ok = 0;
    }
    if (Q.adc_ok) {
        Q.lsb_e = f[A_pot_adc_full_scale_v] / (Q.top_e + 1.0);
        Q.lsb_p = f[A_spring_sensor_range_gauge_pa] / (Q.top_p + 1.0);
        Q.lsb_s = f[A_supply_sensor_range_gauge_pa] / (Q.top_s + 1.0);
    }
    P = Q;
    Py_INCREF(params);
    Py_XSETREF(cached_params, params);
    return FB_OK;
}

/* ------------------------------------------------------------------------------------------
 * The model */

typedef struct {
    double fe, k_out, p_sup, cap_now;
    int relief_on;
} Call;

/* The right-hand side of make_derivatives (= the inlined stage of step_chunks) at
 * (h, v, m, k, w, f): the acceleration and the air mass flow (ḣ = v, K̇ = 0). */
static inline int rhs(const Call *C, double psi_band, double hh, double vv, double mm,
                      double kk, double ww, double ff, double *acc_out, double *mdot_out) {
    double dh = hh - P.H;
    double vol = P.V_H + P.A_W * dh;
    vol = P.v_min > vol ? P.v_min : vol;
    double base, pw, p;
    DIV(base, mm, vol);
    if (py_pow(base, P.gam, &pw)) return FB_POW;
    p = kk * pw;
    double force = (P.A_H - P.ell * dh) * (p - P.patm) + C->fe - ww - P.lam * vv;
    if (dh > P.s_stop) {
        double pen = dh - P.s_stop;
        double fs = P.k_stop * pen + (pen >= P.ramp ? P.c_stop : P.c_ramp * pen) * vv;
        if (fs > 0.0) force -= fs;
    } else if (dh < P.ms_stop) {
        double pen = P.ms_stop - dh;
        double fs = P.k_stop * pen - (pen >= P.ramp ? P.c_stop : P.c_ramp * pen) * vv;
        if (fs > 0.0) force += fs;
    }
    double acc;
    DIV(acc, force * P.g, ww);
    double mdot = 0.0;
    if (ff > 0.0 && p < C->p_sup) {
        double r;
        DIV(r, p, C->p_sup);
        if (r <= P.b_v) {
            mdot = C->cap_now * ff;
        } else {
            double z, s;
            DIV(z, r - P.b_v, 1.0 - P.b_v);
            double q = 1.0 - z * z;
            if (py_sqrt(q > 0.0 ? q : 0.0, &s)) return FB_SQRT;
            mdot = C->cap_now * ff * s;
        }
    }
    if (C->k_out > 0.0) {
        double r, psi, z;
        if (p >= P.patm) {
            DIV(r, P.patm, p);
            if (r <= P.b_n) {
                mdot -= C->k_out * p; /* choked: eq. (8) (= sign * k_out * up * 1.0) */
            } else {
                if (1.0 - r < LAMINAR_BAND) {
                    psi = psi_band * (1.0 - r) / LAMINAR_BAND;
                } else {
                    DIV(z, r - P.b_n, 1.0 - P.b_n);
                    if (py_sqrt(1.0 - z * z, &psi)) return FB_SQRT;
                }
                mdot -= C->k_out * p * psi;
            }
        } else {
            DIV(r, p, P.patm);
            if (r <= P.b_n) {
                psi = 1.0;
            } else if (1.0 - r < LAMINAR_BAND) {
                psi = psi_band * (1.0 - r) / LAMINAR_BAND;
            } else {
                DIV(z, r - P.b_n, 1.0 - P.b_n);
                if (py_sqrt(1.0 - z * z, &psi)) return FB_SQRT;
            }
            mdot -= -1.0 * C->k_out * P.patm * psi;
        }
    }
    if (C->relief_on && p > P.relief_crack_abs) {
        double over;
        DIV(over, p - P.relief_crack_abs, P.relief_over);
        mdot -= P.relief_cap * (over < 1.0 ? over : 1.0);
    }
    *acc_out = acc;
    *mdot_out = mdot;
    return FB_OK;
}

/* One classical RK4 step (_rk4 / the inlined loop of step_chunks). K̇ = 0 here (no heat
 * transfer), and K is finite and positive, so K + c·0.0 = K: K is returned unchanged. */
static int rk4(const Call *C, double psi_band, double h, double v, double m, double k,
               double dt, double w0, double wm, double w1, double f0, double fm, double f1,
               double *ho, double *vo, double *mo) {
    double half = 0.5 * dt;
    double a1, m1, a2, m2, a3, m3, a4, m4;
    int rc;
    if ((rc = rhs(C, psi_band, h, v, m, k, w0, f0, &a1, &m1))) return rc;
    double h2 = h + half * v, v2 = v + half * a1, mm2 = m + half * m1;
    if ((rc = rhs(C, psi_band, h2, v2, mm2, k, wm, fm, &a2, &m2))) return rc;
    double h3 = h + half * v2, v3 = v + half * a2, mm3 = m + half * m2;
    if ((rc = rhs(C, psi_band, h3, v3, mm3, k, wm, fm, &a3, &m3))) return rc;
    double h4 = h + dt * v3, v4 = v + dt * a3, mm4 = m + dt * m3;
    if ((rc = rhs(C, psi_band, h4, v4, mm4, k, w1, f1, &a4, &m4))) return rc;
    double sixth = dt / 6.0;
    *ho = h + sixth * (v + 2.0 * (v2 + v3) + v4);
    *vo = v + sixth * (a1 + 2.0 * (a2 + a3) + a4);
    *mo = m + sixth * (m1 + 2.0 * (m2 + m3) + m4);
    return FB_OK;
}

/* _ramp_weight (min/max spelled out with the comparisons the builtins make) */
static inline double ramp_weight(double w0, double change, int has_target, double target,
                                 double floor_) {
    double w = w0 + change;
    if (has_target) {
        if (change < 0.0) {
            double lo = w0 < target ? w0 : target; /* min(target, w0) */
            w = lo > w ? lo : w;                   /* max(w, lo) */
        } else if (change > 0.0) {
            double hi = w0 > target ? w0 : target; /* max(target, w0) */
            w = hi < w ? hi : w;                   /* min(w, hi) */
        }
    }
    if (change < 0.0 && w < floor_) w = w0 >= floor_ ? floor_ : w0;
    return w;
}

/* substep_limit_s */
static inline int substep_limit(double weight, double *out) {
    double m, rate, s, q;
    DIV(m, P.floor_ > weight ? P.floor_ : weight, P.g);
    DIV(q, P.k_stop, m);
    if (py_sqrt(q, &s)) return FB_SQRT;
    DIV(q, P.c_stop + P.lam, m);
    rate = s + q;
    rate += P.relief_rate;
    DIV(q, 0.5, rate);
    *out = q < P.max_step ? q : P.max_step;
    return FB_OK;
}

static inline int zone(double dh) {
    if (dh > P.s_stop) return dh <= P.s_ramp ? 1 : 2;
    if (dh < -P.s_stop) return dh >= -P.s_ramp ? -1 : -2;
    return 0;
}

static inline double edge(int z0, int z1) {
    int zn = z0 + (z1 > z0 ? 1 : -1);
    if (z0 >= 0 && zn >= 0) return (z0 > zn ? z0 : zn) == 1 ? P.s_stop : P.s_ramp;
    return (z0 < zn ? z0 : zn) == -1 ? -P.s_stop : -P.s_ramp;
}

/* _crossing_fraction */
static int crossing_fraction(double y0, double v0, double y1, double v1, double dt,
                             double *out) {
    double theta;
    DIV(theta, y0, y0 - y1);
    double lo = 0.0, hi = 1.0;
    for (int i = 0; i < 4; i++) {
        double t2 = theta * theta;
        double t3 = t2 * theta;
        double y = (2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + theta) * dt * v0 +
                   (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * dt * v1;
        if ((y > 0.0) == (y0 > 0.0)) lo = theta;
        else hi = theta;
        double dy = (6.0 * t2 - 6.0 * theta) * y0 + (3.0 * t2 - 4.0 * theta + 1.0) * dt * v0 +
                    (-6.0 * t2 + 6.0 * theta) * y1 + (3.0 * t2 - 2.0 * theta) * dt * v1;
        double nxt = dy != 0.0 ? theta - y / dy : 0.5 * (lo + hi);
        theta = (lo < nxt && nxt < hi) ? nxt : 0.5 * (lo + hi);
    }
    *out = theta;
    return FB_OK;
}

typedef struct {
    double w_start, rate, target, floor_, f0, f1, hs;
    int has_target;
} Split;

static inline double w_at(const Split *S, double t) {
    return S->rate != 0.0 ? ramp_weight(S->w_start, S->rate * t, S->has_target, S->target, S->floor_)
                          : S->w_start;
}

static inline double f_at(const Split *S, double t) {
    return S->f0 + (S->f1 - S->f0) * (t / S->hs);
}

/* _split_at_contact_edges (hs > 0, so t / hs never divides by zero) */
static int split_at_contact_edges(const Call *C, double h, double v, double m, double k,
                                  const Split *S, double *ho, double *vo, double *mo) {
    const double H = P.H, psi_band = P.psi_band_rhs, hs = S->hs, f1 = S->f1;
    double t0 = 0.0;
    int rc;
    n_splits++;
    for (int i = 0; i < 4; i++) {
        double rest = hs - t0;
        double fa = f_at(S, t0);
        double wa = w_at(S, t0);
        double y1h, y1v, y1m;
        if ((rc = rk4(C, psi_band, h, v, m, k, rest, wa, w_at(S, t0 + 0.5 * rest), w_at(S, hs),
                      fa, 0.5 * (fa + f1), f1, &y1h, &y1v, &y1m)))
            return rc;
        int z0 = zone(h - H);
        int z1 = zone(y1h - H);
        if (z0 == z1) {
            *ho = y1h, *vo = y1v, *mo = y1m;
            return FB_OK;
        }
        double e = edge(z0, z1);
        double theta;
        if ((rc = crossing_fraction(h - H - e, v, y1h - H - e, y1v, rest, &theta))) return rc;
        if (!(1e-6 < theta && theta < 1.0 - 1e-6)) {
            *ho = y1h, *vo = y1v, *mo = y1m;
            return FB_OK;
        }
        double ta = theta * rest;
        double nh, nv, nm;
        if ((rc = rk4(C, psi_band, h, v, m, k, ta, wa, w_at(S, t0 + 0.5 * ta), w_at(S, t0 + ta),
                      fa, f_at(S, t0 + 0.5 * ta), f_at(S, t0 + ta), &nh, &nv, &nm)))
            return rc;
        h = nh, v = nv, m = nm;
        t0 += ta;
    }
    double rest = hs - t0;
    double fa = f_at(S, t0);
    return rk4(C, psi_band, h, v, m, k, rest, w_at(S, t0), w_at(S, t0 + 0.5 * rest), w_at(S, hs),
               fa, 0.5 * (fa + f1), f1, ho, vo, mo);
}

/* ValveModel.characteristic_fraction */
static inline int char_fraction(double opening, double *out) {
    double x = opening < 0.0 ? 0.0 : opening;
    x = x > 1.0 ? 1.0 : x;
    if (P.linear_valve) {
        *out = x;
        return FB_OK;
    }
    double r = P.rangeability, pw, q;
    if (isnan(x)) {
        /* float_pow: r ** nan is 1.0 for r == 1.0, else nan (and pow agrees) */
        if (!(r > 0.0) || !isfinite(r)) return FB_POW;
        pw = pow(r, x);
    } else if (py_pow(r, x, &pw)) {
        return FB_POW;
    }
    DIV(q, pw - 1.0, r - 1.0);
    *out = q;
    return FB_OK;
}

/* _actuator_step */
static inline void actuator_step(double *pa, double *px, double u, double decay,
                                 double max_move) {
    double a = *pa, x = *px;
    const double hys_half = P.hys_half, db_half = P.db_half;
    const double a_min = -hys_half, a_max = 1.0 + hys_half;
    double target;
    if (u <= 0.0) {
        target = a_min - END_OVERDRIVE;
    } else if (u >= 1.0) {
        target = a_max + END_OVERDRIVE;
    } else {
        double e = u - a;
        if (e > db_half) target = u - db_half;
        else if (e < -db_half) target = u + db_half;
        else target = a;
    }
    if (target != a) {
        double move = (target - a) * (1.0 - decay);
        if (move > max_move) move = max_move;
        else if (move < -max_move) move = -max_move;
        a += move;
        if (a < a_min) a = a_min;
        else if (a > a_max) a = a_max;
    }
    if (a <= a_min) {
        *pa = a, *px = 0.0;
        return;
    }
    if (a >= a_max) {
        *pa = a, *px = 1.0;
        return;
    }
    if (P.stick_half > 0.0) {
        double d = a - x;
        if (d > P.stick_half) x = a - P.slip_back;
        else if (d < -P.stick_half) x = a + P.slip_back;
    } else if (x < a - hys_half) {
        x = a - hys_half;
    } else if (x > a + hys_half) {
        x = a + hys_half;
    }
    if (x < 0.0) x = 0.0;
    else if (x > 1.0) x = 1.0;
    *pa = a, *px = x;
}

#define N_STACK 64

typedef struct {
    /* state */
    long long t_ns;
    double h, v, p, m, x, a, W;
    PyObject *sup_obj; /* inputs.supply_pressure_gauge_pa, passed through (borrowed) */
    /* inputs */
    double u, sup, fe, rate, target, leak;
    int has_target, bleed_open, relief_on, stuck, iso_open;
} Args;

static int read_args(PyObject *state, PyObject *inputs, Args *A, PyObject **sup_owned) {
    int rc;
    PyObject *o = PyObject_GetAttr(state, attr[A_t_ns]);
    if (o == NULL) return FB_ERROR;
    if (!PyLong_CheckExact(o)) {
        Py_DECREF(o);
        return FB_TYPES;
    }
    int overflow = 0;
    A->t_ns = PyLong_AsLongLongAndOverflow(o, &overflow);
    Py_DECREF(o);
    if (A->t_ns == -1 && PyErr_Occurred()) return FB_ERROR;
    if (overflow) return FB_STATE;
    /* state fields: exact floats (an int weight or stem position would be passed through as an
     * int by the Python code) */
    if ((rc = get_float_exact(state, A_height_m, &A->h))) return rc;
    if ((rc = get_float_exact(state, A_velocity_m_s, &A->v))) return rc;
    if ((rc = get_float_exact(state, A_pressure_abs_pa, &A->p))) return rc;
    if ((rc = get_float_exact(state, A_air_mass_kg, &A->m))) return rc;
    if ((rc = get_float_exact(state, A_valve_position, &A->x))) return rc;
    if ((rc = get_float_exact(state, A_valve_actuator_position, &A->a))) return rc;
    if ((rc = get_float_exact(state, A_weight_n, &A->W))) return rc;
    /* inputs */
    if ((rc = get_num(inputs, A_valve_command, &A->u))) return rc;
    o = PyObject_GetAttr(inputs, attr[A_supply_pressure_gauge_pa]);
    if (o == NULL) return FB_ERROR;
    *sup_owned = o;
    if ((rc = as_num(o, &A->sup))) return rc;
    if ((rc = get_num(inputs, A_excitation_force_n, &A->fe))) return rc;
    if ((rc = get_num(inputs, A_weight_rate_n_s, &A->rate))) return rc;
    o = PyObject_GetAttr(inputs, attr[A_weight_target_n]);
    if (o == NULL) return FB_ERROR;
    if (o == Py_None) {
        A->has_target = 0;
        A->target = 0.0;
    } else if (PyFloat_CheckExact(o)) {
        A->has_target = 1;
        A->target = PyFloat_AS_DOUBLE(o);
    } else {
        Py_DECREF(o);
        return FB_TYPES; /* an int target can become the weight, as an int */
    }
    Py_DECREF(o);
    if ((rc = get_num(inputs, A_leak_coefficient_m2_s, &A->leak))) return rc;
    if ((rc = get_bool(inputs, A_bleed_open, &A->bleed_open))) return rc;
    if ((rc = get_bool(inputs, A_relief_enabled, &A->relief_on))) return rc;
    if ((rc = get_bool(inputs, A_valve_stuck, &A->stuck))) return rc;
    if ((rc = get_bool(inputs, A_supply_isolation_open, &A->iso_open))) return rc;
    return FB_OK;
}

/* The body of step_chunks, writing the chunk-end heights and pressures to hbuf/pbuf and the
 * final state to *A. */
static int step_chunks_core(Args *A, double chunk_s, long n_chunks, PyObject *forces,
                            double *hbuf, double *pbuf) {
    int rc;
    const double H = P.H, V_H = P.V_H, A_W = P.A_W, v_min = P.v_min, gam = P.gam;
    const double a_min = P.a_min, a_max = P.a_max, floor_ = P.floor_;
    Call C;
    C.fe = A->fe;
    {
        double leak = A->leak > 0.0 ? A->leak : 0.0; /* max(0.0, leak) */
        DIV(C.k_out, (A->bleed_open ? P.bleed : 0.0) + leak, P.g);
        double ps = A->sup + P.patm;
        C.p_sup = ps > 0.0 ? ps : 0.0; /* max(0.0, ps) */
        DIV(C.cap_now, P.cap * C.p_sup, P.rated_abs);
        C.cap_now *= A->iso_open ? 1.0 : 0.0;
        C.relief_on = A->relief_on;
    }
    const double u = A->u;
    const int stuck = A->stuck;
    const double a_target =
        u <= 0.0 ? a_min - END_OVERDRIVE : (u >= 1.0 ? a_max + END_OVERDRIVE : u);
    const int ideal = P.ideal_positioner && !isnan(u);
    const double rate = A->rate, target = A->target;
    const int has_target = A->has_target;
    const int ramping = rate != 0.0, falling = rate < 0.0;

    double h = A->h, v = A->v, m_air = A->m, p_end = A->p, W = A->W, a = A->a, x = A->x;
    double f0;
    if ((rc = char_fraction(x, &f0))) return rc;
    /* the split's right-hand side: make_derivatives(inputs or inputs with fe), cached on fe */
    int rhs_built = 0;
    double rhs_fe = C.fe, rhs_fe_used = C.fe;
    const double inputs_fe = A->fe;
    double fe = A->fe;
    long n = 0;
    double hs = 0.0, half = 0.0, decay = 0.0, lag_gain = 0.0, max_move = 0.0;
    double dt_lim_prev = -1.0;
    int moving_valve = 0;
    for (long ci = 0; ci < n_chunks; ci++) {
        if (forces != Py_None) {
            if ((rc = as_num(PySequence_Fast_GET_ITEM(forces, ci), &fe))) return rc;
        }
        C.fe = fe;
        double k_gas, base, pw;
        DIV(base, V_H + A_W * (h - H), m_air);
        if (py_pow(base, gam, &pw)) return FB_POW;
        k_gas = p_end * pw;
        if (!(k_gas > 0.0) || !isfinite(k_gas)) return FB_STATE;
        double dt_lim;
        if (P.w_full <= W && (!falling || W + rate * chunk_s >= P.w_full)) {
            dt_lim = P.max_step;
        } else {
            double w_lim = W;
            if (ramping) {
                double we = ramp_weight(W, rate * chunk_s, has_target, target, floor_);
                w_lim = we < W ? we : W; /* min(W, we) */
            }
            if (w_lim >= P.w_full) dt_lim = P.max_step;
            else if ((rc = substep_limit(w_lim, &dt_lim))) return rc;
        }
        if (dt_lim != dt_lim_prev) {
            dt_lim_prev = dt_lim;
            double q;
            DIV(q, chunk_s, dt_lim);
            q = ceil(q - 1e-9);
            if (!isfinite(q) || q > 1e7) return FB_STEPS;
            n = q > 1.0 ? (long)q : 1;
            hs = chunk_s / (double)n;
            half = 0.5 * hs;
            if (P.tau > 0.0) decay = exp(-hs / P.tau);
            else decay = 0.0;
            lag_gain = 1.0 - decay;
            max_move = P.rate_lim * hs;
            moving_valve = !stuck;
        }
        for (long si = 0; si < n; si++) {
            double f1 = f0;
            if (moving_valve) {
                double a1, x1;
                if (ideal) {
                    a1 = a;
                    if (a_target != a) {
                        double move = (a_target - a) * lag_gain;
                        if (move > max_move) move = max_move;
                        else if (move < -max_move) move = -max_move;
                        a1 = a + move;
                        if (a1 < a_min) a1 = a_min;
                        else if (a1 > a_max) a1 = a_max;
                    }
                    x1 = a1 <= a_min ? 0.0 : (a1 >= a_max ? 1.0 : a1);
                } else {
                    a1 = a, x1 = x;
                    actuator_step(&a1, &x1, u, decay, max_move);
                }
                if (x1 != x) {
                    if (P.linear_valve) f1 = x1;
                    else if ((rc = char_fraction(x1, &f1))) return rc;
                } else if (a1 == a) {
                    moving_valve = 0;
                }
                a = a1;
                x = x1;
            }
            double fm = 0.5 * (f0 + f1);
            double wm, w1;
            if (ramping) {
                wm = W + rate * half;
                w1 = W + rate * hs;
                if (has_target) {
                    if (falling) {
                        double lo = target > W ? W : target;
                        wm = lo > wm ? lo : wm;
                        w1 = lo > w1 ? lo : w1;
                    } else {
                        double hi = target < W ? W : target;
                        wm = hi < wm ? hi : wm;
                        w1 = hi < w1 ? hi : w1;
                    }
                }
                if (falling) {
                    if (wm < floor_) wm = floor_ <= W ? floor_ : W;
                    if (w1 < floor_) w1 = floor_ <= W ? floor_ : W;
                }
            } else {
                wm = w1 = W;
            }
            double hh, vv, mm;
            if ((rc = rk4(&C, P.psi_band, h, v, m_air, k_gas, hs, W, wm, w1, f0, fm, f1, &hh,
                          &vv, &mm)))
                return rc;
            if (zone(h - H) != zone(hh - H)) {
                if (!rhs_built || rhs_fe != fe) {
                    rhs_built = 1;
                    rhs_fe = fe;
                    rhs_fe_used = fe == inputs_fe ? inputs_fe : fe;
                }
                Call CS = C;
                CS.fe = rhs_fe_used;
                Split S = {W, rate, target, floor_, f0, f1, hs, has_target};
                if ((rc = split_at_contact_edges(&CS, h, v, m_air, k_gas, &S, &hh, &vv, &mm)))
                    return rc;
            }
            h = hh;
            v = vv;
            m_air = mm;
            W = w1;
            f0 = f1;
        }
        double vol = V_H + A_W * (h - H);
        vol = v_min > vol ? v_min : vol;
        DIV(base, m_air, vol);
        if (py_pow(base, gam, &pw)) return FB_POW;
        p_end = k_gas * pw;
        hbuf[ci] = h;
        pbuf[ci] = p_end;
    }
    A->h = h, A->v = v, A->p = p_end, A->m = m_air, A->x = x, A->a = a, A->W = W;
    return FB_OK;
}

static PyObject *fast_step_chunks(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError, "step_chunks takes 8 positional arguments");
        return NULL;
    }
    if (state_cls == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "_fastplant.configure(PlantState) was not called");
        return NULL;
    }
    PyObject *state = args[0], *inputs = args[1], *params = args[4];
    PyObject *forces_in = args[5], *heights = args[6], *pressures = args[7];
    PyObject *forces = Py_None, *sup_owned = NULL, *result = NULL;
    double hstack[N_STACK], pstack[N_STACK], *hbuf = hstack, *pbuf = pstack;
    int rc = FB_OK;
    long n_chunks = 0;
    double chunk_s = 0.0;
    Args A;
    n_step_calls++;

    if ((rc = as_num(args[2], &chunk_s))) goto done;
    if (!PyLong_CheckExact(args[3])) {
        rc = FB_ARGS;
        goto done;
    }
    {
        int overflow = 0;
        long long nc = PyLong_AsLongLongAndOverflow(args[3], &overflow);
        if (nc == -1 && PyErr_Occurred()) {
            rc = FB_ERROR;
            goto done;
        }
        if (overflow || nc < 1 || nc > 1000000) {
            rc = FB_ARGS;
            goto done;
        }
        n_chunks = (long)nc;
    }
    if (!(chunk_s > 0.0) || !isfinite(chunk_s)) {
        rc = FB_ARGS;
        goto done;
    }
    if ((heights != Py_None && !PyList_CheckExact(heights)) ||
        (pressures != Py_None && !PyList_CheckExact(pressures))) {
        rc = FB_ARGS;
        goto done;
    }
    if (forces_in != Py_None) {
        if (!PyList_CheckExact(forces_in) && !PyTuple_CheckExact(forces_in)) {
            rc = FB_ARGS;
            goto done;
        }
        if (PySequence_Fast_GET_SIZE(forces_in) != n_chunks) {
            rc = FB_ARGS; /* Python raises ValueError */
            goto done;
        }
        forces = forces_in;
        Py_INCREF(forces); /* a list could shrink under us only through Python code: none runs */
    }
    if ((rc = load_params(params))) goto done;
    if (!P.ok) {
        rc = FB_PARAMS;
        goto done;
    }
    if (isfinite(P.tau_th)) {
        rc = FB_HEAT;
        goto done;
    }
    if ((rc = read_args(state, inputs, &A, &sup_owned))) goto done;
    /* dt_ns = round(chunk_s * 1e9); t_ns + n_chunks * dt_ns */
    long long t_end;
    {
        double d = nearbyint(chunk_s * 1e9);
        if (!(fabs(d) < 9.0e18)) {
            rc = FB_STATE;
            goto done;
        }
        long long dt_ns = (long long)d, prod;
        if (__builtin_mul_overflow((long long)n_chunks, dt_ns, &prod) ||
            __builtin_add_overflow(A.t_ns, prod, &t_end)) {
            rc = FB_STATE;
            goto done;
        }
    }
    if (n_chunks > N_STACK) {
        hbuf = PyMem_Malloc(2 * (size_t)n_chunks * sizeof(double));
        if (hbuf == NULL) {
            PyErr_NoMemory();
            rc = FB_ERROR;
            goto done;
        }
        pbuf = hbuf + n_chunks;
    }
    if ((rc = step_chunks_core(&A, chunk_s, n_chunks, forces, hbuf, pbuf))) goto done;
    /* success: report the chunk ends, build the state */
    for (long i = 0; i < n_chunks; i++) {
        if (heights != Py_None) {
            PyObject *f = PyFloat_FromDouble(hbuf[i]);
            if (f == NULL || PyList_Append(heights, f) < 0) {
                Py_XDECREF(f);
                rc = FB_ERROR;
                goto done;
            }
            Py_DECREF(f);
        }
        if (pressures != Py_None) {
            PyObject *f = PyFloat_FromDouble(pbuf[i]);
            if (f == NULL || PyList_Append(pressures, f) < 0) {
                Py_XDECREF(f);
                rc = FB_ERROR;
                goto done;
            }
            Py_DECREF(f);
        }
    }
    {
        PyObject *fields[9];
        fields[0] = PyLong_FromLongLong(t_end);
        fields[1] = PyFloat_FromDouble(A.h);
        fields[2] = PyFloat_FromDouble(A.v);
        fields[3] = PyFloat_FromDouble(A.p);
        fields[4] = PyFloat_FromDouble(A.m);
        fields[5] = PyFloat_FromDouble(A.x);
        fields[6] = PyFloat_FromDouble(A.a);
        fields[7] = PyFloat_FromDouble(A.W);
        fields[8] = sup_owned;
        Py_INCREF(sup_owned);
        int bad = 0;
        for (int i = 0; i < 9; i++) bad |= fields[i] == NULL;
        if (!bad) result = PyObject_Vectorcall(state_cls, fields, 9, NULL);
        for (int i = 0; i < 9; i++) Py_XDECREF(fields[i]);
        if (result == NULL) rc = FB_ERROR;
    }
done:
    if (hbuf != hstack) PyMem_Free(hbuf);
    Py_XDECREF(sup_owned);
    if (forces != Py_None) Py_DECREF(forces);
    if (rc == FB_ERROR) {
        Py_XDECREF(result);
        return NULL;
    }
    if (rc != FB_OK) {
        n_step_fb[rc]++;
        Py_RETURN_NONE;
    }
    return result;
}

/* ------------------------------------------------------------------------------------------
 * adc_boxcar */

/* The clipped code of round(x) (round-half-even), as a double: (0 if c < 0 else (top if c >
 * top else c)); + 0.0 turns nearbyint's -0.0 into round()'s 0. */
static inline int adc_code(double x, double top, double *out) {
    if (!isfinite(x)) return FB_ROUND;
    double c = nearbyint(x) + 0.0;
    *out = c < 0.0 ? 0.0 : (c > top ? top : c);
    return FB_OK;
}

static inline int list_float(PyObject *list, Py_ssize_t i, double *out) {
    PyObject *o = PyList_GET_ITEM(list, i);
    if (!PyFloat_CheckExact(o)) return FB_TYPES;
    *out = PyFloat_AS_DOUBLE(o);
    return FB_OK;
}

static PyObject *fast_adc_boxcar(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "adc_boxcar takes 6 positional arguments");
        return NULL;
    }
    PyObject *params = args[0], *heights = args[1], *pressures = args[2], *normals = args[4];
    int rc = FB_OK;
    double sup = 0.0;
    Py_ssize_t n = 0, start = 0;
    double acc_e = 0.0, acc_p = 0.0, acc_s = 0.0;
    n_adc_calls++;
    if (!PyList_CheckExact(heights) || !PyList_CheckExact(pressures) ||
        (normals != Py_None && !PyList_CheckExact(normals))) {
        rc = FB_ARGS;
        goto done;
    }
    n = PyList_GET_SIZE(heights);
    if (n == 0 || PyList_GET_SIZE(pressures) != n) {
        rc = FB_ARGS;
        goto done;
    }
    if ((rc = as_num(args[3], &sup))) goto done;
    if (normals != Py_None) {
        if (!PyLong_CheckExact(args[5])) {
            rc = FB_ARGS;
            goto done;
        }
        start = PyLong_AsSsize_t(args[5]);
        if (start == -1 && PyErr_Occurred()) {
            PyErr_Clear();
            rc = FB_ARGS;
            goto done;
        }
        if (start < 0 || start > PyList_GET_SIZE(normals) - 3 * n) {
            rc = FB_ARGS;
            goto done;
        }
    }
    if ((rc = load_params(params))) goto done;
    if (!P.adc_ok) {
        rc = FB_PARAMS;
        goto done;
    }
    {
        const double E_H = P.E_H, G_f = P.G_f, H = P.H, e_max = P.e_max, patm = P.patm;
        const double sd_e = P.sd_e, sd_p = P.sd_p, sd_s = P.sd_s;
        const double lsb_e = P.lsb_e, lsb_p = P.lsb_p, lsb_s = P.lsb_s;
        if (lsb_e == 0.0 || lsb_p == 0.0 || lsb_s == 0.0) {
            rc = FB_DIV;
            goto done;
        }
        Py_ssize_t j = start;
        for (Py_ssize_t i = 0; i < n; i++) {
            double hi, pi, n0 = 0.0, n1 = 0.0, n2 = 0.0, c;
            if ((rc = list_float(heights, i, &hi))) goto done;
            if ((rc = list_float(pressures, i, &pi))) goto done;
            if (normals != Py_None) {
                if ((rc = list_float(normals, j, &n0))) goto done;
                if ((rc = list_float(normals, j + 1, &n1))) goto done;
                if ((rc = list_float(normals, j + 2, &n2))) goto done;
            }
            double e = E_H + G_f * (hi - H);
            e = e < 0.0 ? 0.0 : e;
            e = e_max < e ? e_max : e;
            if ((rc = adc_code((e + sd_e * n0) / lsb_e, P.top_e, &c))) goto done;
            acc_e += c * lsb_e;
            if ((rc = adc_code((pi - patm + sd_p * n1) / lsb_p, P.top_p, &c))) goto done;
            acc_p += c * lsb_p;
            if ((rc = adc_code((sup + sd_s * n2) / lsb_s, P.top_s, &c))) goto done;
            acc_s += c * lsb_s;
            j += 3;
        }
    }
done:
    if (rc == FB_ERROR) return NULL;
    if (rc != FB_OK) {
        n_adc_fb[rc]++;
        Py_RETURN_NONE;
    }
    double dn = (double)n;
    return Py_BuildValue("(ddd)", acc_e / dn, acc_p / dn, acc_s / dn);
}

/* ------------------------------------------------------------------------------------------
 * Module */

static PyObject *fast_configure(PyObject *self, PyObject *cls) {
    (void)self;
    Py_INCREF(cls);
    Py_XSETREF(state_cls, cls);
    Py_XSETREF(cached_params, NULL);
    Py_RETURN_NONE;
}

static PyObject *counts_dict(unsigned long long calls, const unsigned long long *fb) {
    PyObject *d = PyDict_New();
    if (d == NULL) return NULL;
    PyObject *v = PyLong_FromUnsignedLongLong(calls);
    if (v == NULL || PyDict_SetItemString(d, "calls", v) < 0) goto fail;
    Py_DECREF(v);
    for (int i = 1; i < FB_NREASONS; i++) {
        v = PyLong_FromUnsignedLongLong(fb[i]);
        if (v == NULL || PyDict_SetItemString(d, fb_names[i], v) < 0) goto fail;
        Py_DECREF(v);
    }
    return d;
fail:
    Py_XDECREF(v);
    Py_DECREF(d);
    return NULL;
}

static PyObject *fast_stats(PyObject *self, PyObject *unused) {
    (void)self, (void)unused;
    PyObject *s = counts_dict(n_step_calls, n_step_fb);
    PyObject *a = s ? counts_dict(n_adc_calls, n_adc_fb) : NULL;
    if (a == NULL) {
        Py_XDECREF(s);
        return NULL;
    }
    PyObject *v = PyLong_FromUnsignedLongLong(n_splits);
    if (v == NULL || PyDict_SetItemString(s, "splits", v) < 0) {
        Py_XDECREF(v);
        Py_DECREF(s);
        Py_DECREF(a);
        return NULL;
    }
    Py_DECREF(v);
    return Py_BuildValue("{sNsN}", "step_chunks", s, "adc_boxcar", a);
}

static PyObject *fast_reset_stats(PyObject *self, PyObject *unused) {
    (void)self, (void)unused;
    n_step_calls = n_adc_calls = n_splits = 0;
    for (int i = 0; i < FB_NREASONS; i++) n_step_fb[i] = n_adc_fb[i] = 0;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"step_chunks", (PyCFunction)(void (*)(void))fast_step_chunks, METH_FASTCALL,
     "step_chunks(state, inputs, chunk_s, n_chunks, params, forces, heights, pressures)\n"
     "sim_plant.model.step_chunks in C; None: run the Python code (nothing was changed)."},
    {"adc_boxcar", (PyCFunction)(void (*)(void))fast_adc_boxcar, METH_FASTCALL,
     "adc_boxcar(params, heights, pressures_abs, supply_gauge_pa, normals, start)\n"
     "sim_plant.model.adc_boxcar in C; None: run the Python code."},
    {"configure", fast_configure, METH_O, "configure(PlantState): the class to build."},
    {"stats", fast_stats, METH_NOARGS, "Calls, contact-edge splits and fallbacks by reason."},
    {"reset_stats", fast_reset_stats, METH_NOARGS, "Zero the counters of stats()."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "sim_plant._fastplant",
    "C fast path of sim_plant.model.step_chunks and adc_boxcar (bit-for-bit the Python code).",
    -1, methods, NULL, NULL, NULL, NULL,
};

#ifndef FASTPLANT_SOURCE_SHA256
#define FASTPLANT_SOURCE_SHA256 ""
#endif

PyMODINIT_FUNC PyInit__fastplant(void) {
    for (int i = 0; i < A_N; i++) {
        attr[i] = PyUnicode_InternFromString(attr_names[i]);
        if (attr[i] == NULL) return NULL;
    }
    PyObject *m = PyModule_Create(&moduledef);
    if (m == NULL) return NULL;
    /* sha256 of the source this was built from (setup.py): sim_plant.model refuses a stale build */
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", FASTPLANT_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
