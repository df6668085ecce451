"""A learner killed while saving leaves the previous hierarchy loadable.

A real process saves a hierarchy over and over (each save a different, recognisable
content, large enough that a save takes a while) and is SIGKILLed at random moments;
after every kill the file must load and hold one complete save, never a mix."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from controller.learning.store import load
from controller.run import PACKAGE_ROOT, peer_env

CHILD = r"""
import sys
import numpy as np
from controller.learning.config import LearningConfig
from controller.learning.hierarchy import Hierarchy
from controller.learning.layer import Layer
from controller.learning.store import save

path = sys.argv[1]
h = Hierarchy(LearningConfig())
layer = Layer(h.n_bottom_states, h.n_bottom_actions, h.cfg.layer(0), 0)
for g in range(40):
    layer.add_module(g)
h.layers.append(layer)
i = 0
while True:
    i += 1
    layer.Q[:] = i  # every entry says which save this is
    save(h, path)
    print("saved", i, flush=True)
"""


def test_sigkill_during_save_leaves_a_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "hierarchy.npz"
    rng = random.Random(1)
    kills = 0
    seen: list[int] = []
    for _ in range(8):
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(path)],
            stdout=subprocess.PIPE,
            text=True,
            env=peer_env(),
            cwd=PACKAGE_ROOT,
        )
        assert proc.stdout is not None
        line = proc.stdout.readline()  # one save done: there is a previous file
        assert line.startswith("saved"), line
        time.sleep(rng.uniform(0.0, 0.25))  # somewhere inside a later save
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        h = load(path)  # must not raise
        q = h.layers[0].Q
        assert q.shape == (40, 162, 9)
        assert np.all(q == q.flat[0]), "a mix of two saves"
        seen.append(int(q.flat[0]))
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != path.name]
    print(
        f"\n{kills} SIGKILLs during saving: the file loaded every time, holding save "
        f"#{seen}; {len(leftovers)} temporary file(s) left (the next save removes them)"
    )
    assert kills == 8
    # each child's first save removed what the killed one before it left: at most the
    # last killed save's temporary file is left, a dot-file beside the hierarchy
    assert len(leftovers) <= 1 and all(p.startswith(".hierarchy.npz.") for p in leftovers), (
        leftovers
    )
    assert os.path.getsize(path) > 100_000
