"""A single-producer single-consumer ring of fixed-size slots in shared memory.

The loop process and the I/O process of the daemon talk through two of these
(:mod:`airspring_rt.app.loopproc`): cycle reports and messages loop → I/O, commands and new
cycles I/O → loop. Fixed layout, no locks, no allocation in the shared block:

``[head u64][pad][tail u64][pad][dropped u64][pad] slot 0 … slot n-1``

each slot ``[length u32][payload …]`` of ``slot_bytes``. Only the producer writes ``head`` and
``dropped``, only the consumer ``tail`` (each on a cache line of its own). The producer writes
the slot, then advances ``head``; the consumer reads the slot, then advances ``tail``. On x86
(total store order) a reader never sees a head ahead of its slot's bytes. :meth:`offer` never
waits: a full ring, or a payload too large for a slot, is refused and counted in ``dropped``.

The three counters are read and written through a ``memoryview`` cast to ``Q``: an item
assignment is one aligned 8-byte ``memcpy`` (a single store on x86-64), so the other process
sees the old value or the new one. ``struct.pack_into`` must not be used for them: CPython's
``s_pack_internal`` first ``memset`` s the destination to zero and then packs, so for a moment
the shared counter reads 0. A producer that read ``tail`` as 0 refused a report as "ring full"
(one report lost every few thousand cycles, the recording's seq gap that failed CI at stop 17;
``tests/test_loopproc.py::test_counters_are_never_seen_torn_by_the_other_process`` saw 79,752
of 1.56 million cross-process reads of a counter go backwards before this, none after).

The block is an anonymous ``memfd`` mapped in both processes: the child inherits the file
descriptor (``pass_fds``) and maps it again (:meth:`Ring.attach`); nothing is left behind in
``/dev/shm`` by a crash of either.
"""

from __future__ import annotations

import mmap
import os
import pickle
import platform
import struct
from typing import Any

#: The machines whose memory order this ring's plain stores and loads are proven on: x86
#: (total store order). On a weakly ordered CPU (ARM, POWER, RISC-V) a reader may see ``head``
#: before the slot's bytes; the ring would need real atomics or fences there.
TSO_MACHINES = frozenset({"x86_64", "amd64", "i386", "i486", "i586", "i686", "x86"})


def ordering_blockers(machine: str | None = None) -> tuple[str, ...]:
    """A pre-arm refusal on a machine whose memory order the ring does not hold on (the
    daemon still runs, records and shows status there; it does not arm)."""
    m = (platform.machine() if machine is None else machine) or "unknown"
    if m.lower() in TSO_MACHINES:
        return ()
    return (
        f"platform: this {m} machine is not x86; the loop's shared-memory rings rely on x86 "
        "total store order (airspring_rt/app/shmring.py) and are not proven here",
    )


_U32 = struct.Struct("<I")
_HEAD, _TAIL, _DROPPED = 0, 64, 128
_HEADER = 192


class Ring:
    """SPSC ring; one process calls :meth:`offer`, the other :meth:`take` / :meth:`drain`."""

    def __init__(self, slots: int, slot_bytes: int, *, fd: int | None = None) -> None:
        if slots < 2 or slot_bytes < 16:
            raise ValueError(f"ring needs >= 2 slots of >= 16 bytes, got {slots} × {slot_bytes}")
        self.slots = slots
        self.slot_bytes = slot_bytes
        size = _HEADER + slots * slot_bytes
        if fd is None:
            fd = os.memfd_create("airspring-ring", 0)  # inheritable only where passed
            os.ftruncate(fd, size)
        self.fd = fd
        self._map = mmap.mmap(fd, size)
        self._buf = memoryview(self._map)
        self._words = self._buf[:_HEADER].cast("Q")  # the counters: single 8-byte stores

    def descriptor(self) -> tuple[int, int, int]:
        """What the other process needs to :meth:`attach` (its fd passed with ``pass_fds``)."""
        return (self.fd, self.slots, self.slot_bytes)

    @classmethod
    def attach(cls, descriptor: tuple[int, int, int]) -> Ring:
        fd, slots, slot_bytes = descriptor
        return cls(slots, slot_bytes, fd=fd)

    # -- counters ---------------------------------------------------------------------------

    def _get(self, off: int) -> int:
        return int(self._words[off >> 3])

    def _put(self, off: int, v: int) -> None:
        self._words[off >> 3] = v  # never struct.pack_into: it zeroes the word first

    @property
    def dropped(self) -> int:
        """Payloads refused by :meth:`offer` (ring full or too large)."""
        return self._get(_DROPPED)

    @property
    def head(self) -> int:
        """Payloads written so far."""
        return self._get(_HEAD)

    def pending(self) -> int:
        return self._get(_HEAD) - self._get(_TAIL)

    def free(self) -> int:
        return self.slots - self.pending()

    # -- producer ---------------------------------------------------------------------------

    def offer(self, payload: bytes) -> bool:
        """Write one payload if a slot is free and it fits; never waits. False: dropped."""
        head = self._get(_HEAD)
        n = len(payload)
        if head - self._get(_TAIL) >= self.slots or n > self.slot_bytes - 4:
            self._put(_DROPPED, self._get(_DROPPED) + 1)
            return False
        off = _HEADER + (head % self.slots) * self.slot_bytes
        _U32.pack_into(self._buf, off, n)
        self._buf[off + 4 : off + 4 + n] = payload
        self._put(_HEAD, head + 1)
        return True

    def offer_obj(self, obj: object) -> bool:
        return self.offer(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))

    # -- consumer ---------------------------------------------------------------------------

    def take(self) -> bytes | None:
        tail = self._get(_TAIL)
        if tail >= self._get(_HEAD):
            return None
        off = _HEADER + (tail % self.slots) * self.slot_bytes
        (n,) = _U32.unpack_from(self._buf, off)
        data = bytes(self._buf[off + 4 : off + 4 + n])
        self._put(_TAIL, tail + 1)
        return data

    def drain(self, limit: int) -> list[Any]:
        """Up to ``limit`` payloads, unpickled, oldest first."""
        out: list[Any] = []
        for _ in range(limit):
            data = self.take()
            if data is None:
                break
            out.append(pickle.loads(data))  # our own process wrote it
        return out
