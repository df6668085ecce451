"""Save / load of a whole hierarchy: exact round trip, atomic write, clear errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from controller.learning import (
    Hierarchy,
    HierarchyFileError,
    LearningConfig,
    TaskStrategy,
    load,
    save,
)
from controller.learning import store as store_mod
from controller.learning.gridworld import GridWorld
from hal.errors import ConfigError


@pytest.fixture(scope="module")
def small() -> tuple[Hierarchy, GridWorld]:
    world = GridWorld(16, 1)
    cfg = LearningConfig.from_dict(
        {
            "seed": 9,
            "bottom_layer": {"gamma": 0.8, "theta_add": 0.5, "min_updates": 0},
            "upper_layer": {"min_updates": 0, "theta_add": 0.45},
        }
    )
    h = Hierarchy(cfg, world.n_states, 9)
    h.build_layer(0, world.random_transitions(3000, seed=1))
    ex = h.explorer(1)
    s, _ = world.reset(seed=2)
    while len(ex.items) < 100:
        s, *_ = world.step(ex.step(s, 1.0).action)
    h.build_layer(1, ex.transitions())
    return h, world


def test_round_trip_is_exact(tmp_path, small) -> None:
    h, world = small
    p = save(h, tmp_path / "h.npz")
    g = load(p)
    assert g.cfg == h.cfg and len(g.layers) == len(h.layers) == 2
    for a, b in zip(h.layers, g.layers, strict=True):
        np.testing.assert_array_equal(a.Q, b.Q)
        assert a.goals.tolist() == b.goals.tolist() and a.ids.tolist() == b.ids.tolist()
        assert a.n_updates.tolist() == b.n_updates.tolist() and a.next_id == b.next_id
        assert a.cfg == b.cfg
    for ta, tb in zip(h.data, g.data, strict=True):
        for f in ta.FIELDS:
            np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f))
    target = world.state_of((15, 0))
    da = TaskStrategy(h, target).decide(world.state_of((2, 0)))
    db = TaskStrategy(g, target).decide(world.state_of((2, 0)))
    assert da.to_dict() == db.to_dict()


def test_truncated_and_foreign_files_give_clear_errors(tmp_path, small) -> None:
    h, _ = small
    p = save(h, tmp_path / "h.npz")
    raw = p.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(HierarchyFileError, match="truncated or foreign"):
        load(cut)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a hierarchy" * 10)
    with pytest.raises(HierarchyFileError):
        load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    with pytest.raises(HierarchyFileError, match="no header"):
        load(other)
    wrong = tmp_path / "wrong.npz"
    np.savez(wrong, header=np.array(json.dumps({"format": "something-else", "version": 1})))
    with pytest.raises(HierarchyFileError, match="not a strata-hierarchy file"):
        load(wrong)
    newer = tmp_path / "newer.npz"
    with zipfile.ZipFile(p) as z:
        header = json.loads(str(np.load(p)["header"]))
        assert header["version"] == 1 and "header.npy" in z.namelist()
    header["version"] = 99
    arrays = dict(np.load(p))
    arrays["header"] = np.array(json.dumps(header))
    np.savez(newer, **arrays)
    with pytest.raises(HierarchyFileError, match="version 99"):
        load(newer)
    bad = dict(np.load(p))
    bad["L0_Q"] = bad["L0_Q"][:, :3]
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(HierarchyFileError, match="do not match"):
        load(tmp_path / "bad.npz")
    with pytest.raises(ConfigError):  # catchable as the project's config error too
        load(tmp_path / "missing.npz")


def test_a_crash_during_save_leaves_the_previous_file_intact(tmp_path, small, monkeypatch) -> None:
    h, _ = small
    p = save(h, tmp_path / "h.npz")
    before = p.read_bytes()

    def crash(f, **arrays):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(store_mod.np, "savez", crash)
    with pytest.raises(OSError, match="disk full"):
        save(h, p)
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["h.npz"]  # no temporary left behind
    monkeypatch.undo()
    assert load(p).layers[0].n_modules == h.layers[0].n_modules


def test_a_save_removes_only_what_dead_saves_of_the_same_file_left(tmp_path) -> None:
    import os
    import socket
    import subprocess
    import sys

    from controller.learning import store

    world = GridWorld(6, 1)
    h = Hierarchy(LearningConfig.from_dict({"seed": 1}), world.n_states, 9)
    h.build_layer(0, world.random_transitions(200, seed=1))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = socket.gethostname()
    path = tmp_path / "h.npz"
    stale = tmp_path / f".h.npz.{host}-{dead.pid}.abc_12.tmp"  # a killed save of h.npz
    keep = [
        tmp_path / f".h.npz.{host}-{os.getppid()}.xyz.tmp",  # a live process's save
        tmp_path / f".h.npz.other-host-{dead.pid}.q1.tmp",  # another machine's
        tmp_path / f".h.npz.424242.{host}-{dead.pid}.z.tmp",  # a save of h.npz.424242
        tmp_path / f".h.npz.{host}-99999999999999999999.z.tmp",
    ]  # not a pid
    for f in [stale, *keep]:
        f.write_bytes(b"partial")
    store.save(h, path)
    assert not stale.exists()
    assert all(f.exists() for f in keep)
    assert store.load(path).layers[0].n_modules == h.layers[0].n_modules
