"""The hostile-input suite: >= 10 000 mutated real messages, MCAP logs and hierarchy
files (tests/faults/fuzz_files.py). The only outcomes allowed are acceptance and the
project's own errors (MessageError, LogError, HierarchyFileError: one line, no
traceback, from the CLIs); never another exception type, never a case past its time
bound. The three kinds run as child processes side by side (seeded: reproducible)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.faults.fuzz_files import KINDS

ROOT = Path(__file__).resolve().parents[2]
CASES = 10_000
SEEDS = {"messages": 11, "mcap": 12, "hierarchy": 13}
#: the project's error types each kind may end in
ALLOWED = {
    "messages": {"MessageError"},
    "mcap": {"LogFormatError", "LogTruncatedError", "LogFileError"},
    "hierarchy": {"HierarchyFileError"},
}


@pytest.mark.slow
def test_hostile_files_end_in_success_or_our_errors(tmp_path: Path) -> None:
    # tmpfs when there is one: recover fsyncs every output, which is all a disk's cost
    shm = Path("/dev/shm")
    work = Path(
        __import__("tempfile").mkdtemp(
            dir=shm if shm.is_dir() and os.access(shm, os.W_OK) else tmp_path
        )
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    procs = {
        k: subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.faults.fuzz_files",
                k,
                str(CASES),
                str(SEEDS[k]),
                str(work / k),
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in KINDS
    }
    results = {}
    try:
        for k, p in procs.items():
            out, err = p.communicate(timeout=280)
            assert p.returncode == 0, err[-3000:]
            results[k] = json.loads(out)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        shutil.rmtree(work, ignore_errors=True)
    wall = time.monotonic() - t0
    for k in KINDS:
        r = results[k]
        counts = r["counts"]
        line = ", ".join(f"{o} {n}" for o, n in sorted(counts.items(), key=lambda x: -x[1]))
        extra = f"; paths {r['paths']}" if r.get("paths") else ""
        print(f"hostile {k}: {sum(counts.values())} cases in {r['seconds']:.1f} s: {line}{extra}")
    print(f"hostile suite: {wall:.1f} s wall for {len(KINDS)} x {CASES} cases")
    for k in KINDS:
        counts, examples = results[k]["counts"], results[k]["examples"]
        assert sum(counts.values()) == CASES
        bad = {o: examples[o] for o in counts if o != "accepted" and o not in ALLOWED[k]}
        assert not bad, (k, bad)
        # the mutations reach both ends: some inputs survive, most are refused
        assert (
            counts.get("accepted", 0) > 0 and sum(counts.values()) - counts["accepted"] > CASES // 4
        )
