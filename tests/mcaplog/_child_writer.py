"""A recorder stand-in run as a subprocess by the tests: writes with LogWriter.

Usage: python -m tests.mcaplog._child_writer OUT MODE
  MODE "kill":   3 batches, each flushed and reported ("flushed N"), then more messages
                 left in memory ("pending P"), then it waits to be SIGKILLed.
  MODE "run":    writes OUT.run.mcap freely (chunks finished by size in the writer
                 thread), reporting "flushed N" whenever it grows, until killed.
  MODE "signal": signal handlers installed, writes until a signal, reports "ready"; if
                 still alive 15 s later, prints every thread's stack and exits.
Message i has sequence i and a payload derived from i (payload(i)), so the parent can
check every recovered byte.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import time

from controller.mcaplog.writer import LogWriter, install_signal_handlers


def payload(i: int, size: int) -> bytes:
    return (i.to_bytes(4, "little") * (size // 4 + 1))[:size]


def main() -> None:
    out, mode = sys.argv[1], sys.argv[2]
    # Large chunks: a chunk is only finished by flush(), so what is on disk is known.
    w = LogWriter(
        out, chunk_size=64 * 1024 * 1024, flush_interval_s=3600.0, seed=7, config={"mode": mode}
    )
    img = w.add_channel(
        "strata/camera/front", "foxglove.RawImage", "protobuf", b"\x01\x02", "protobuf"
    )
    odo = w.add_channel("strata/odometry", "strata.Odometry", "protobuf", b"\x03", "protobuf")
    i = 0

    def tick() -> None:
        nonlocal i
        for ch, size in ((img, 30_000), (img, 30_000), (odo, 64)):
            w.write(ch, payload(i, size), 1_000_000 * i, 1_000_000 * i, i)
            i += 1

    if mode == "kill":
        for batch in (20, 35, 11):
            for _ in range(batch):
                tick()
            st = w.flush()
            print(f"flushed {st.messages_flushed}", flush=True)
        for _ in range(9):
            tick()
        print(f"pending {i}", flush=True)
        time.sleep(60)
    elif mode == "run":
        # Free-running, chunks finished by size (~64 kB) in the writer thread: the
        # parent kills it at an arbitrary moment.
        w2 = LogWriter(out + ".run.mcap", chunk_size=64 * 1024)
        img = w2.add_channel(
            "strata/camera/front", "foxglove.RawImage", "protobuf", b"\x01\x02", "protobuf"
        )
        odo = w2.add_channel("strata/odometry", "strata.Odometry", "protobuf", b"\x03", "protobuf")
        w, last = w2, -1
        print("ready", flush=True)
        while True:
            tick()
            flushed = w.stats().messages_flushed
            if flushed != last:
                print(f"flushed {flushed}", flush=True)
                last = flushed
            time.sleep(0.0005)
    else:
        # Python makes SIGINT raise KeyboardInterrupt only if SIGINT was not ignored when
        # it started; a child of a background job (`cmd &` in a script: SIGINT ignored)
        # inherits SIG_IGN, and the handler then finishes the file and, as before the
        # signal, ignores it. What the test checks is the foreground case: say so here.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        install_signal_handlers(w)
        # A signal that does not finish the file and stop this process within 15 s (the
        # parent waits 20) is a hang: print every thread's stack to stderr, which the
        # test shows, and exit, so that the failure says where it hung. (It "hung" twice
        # in fresh-clone CI runs started in the background, 22 Dec: SIGINT inherited as
        # ignored, see above; never in foreground runs.)
        faulthandler.dump_traceback_later(15.0, exit=True)
        print("ready", flush=True)
        try:
            while True:
                tick()
                time.sleep(0.001)
        except KeyboardInterrupt:
            print(f"accepted {w.stats().messages_received}", flush=True)
            sys.exit(130)
        except SystemExit:
            print(f"accepted {w.stats().messages_received}", flush=True)
            raise


if __name__ == "__main__":
    main()
