"""SimHardware.save_state / restore_state: a speculative tick undone leaves no trace.

The hal's speculation (controller/peers/speculation.py) steps and renders tick k+1 on
a guessed command and, when the real one differs, goes back. That is only allowed if
going back is exact: a run with guesses (right and wrong) must give the same bits,
tick by tick, as a run without, contacts with the ball and the drive's timeouts
included.
"""

from __future__ import annotations

import numpy as np

from controller.config import load_config
from sim_backend.drive import SimDrive
from sim_backend.hardware import SimHardware


def _hw(tmp_path) -> SimHardware:
    f = tmp_path / "world.toml"
    # the ball right in front of the robot: the run pushes it (contacts)
    f.write_text('[start]\nmode = "fixed"\nrobot = [-1.0, 0.0, 0.0]\nball = [-0.6, 0.05]\n')
    return SimHardware(load_config(overrides={"sim": {"world": str(f)}}), seed=3)


def _commands(n: int) -> list[tuple[float, float] | None]:
    """Held torques (N m), changed now and then; None: a tick without a command."""
    rng = np.random.default_rng(7)
    out: list[tuple[float, float] | None] = []
    cmd = (0.4, 0.4)
    for k in range(n):
        if k % 9 == 0:
            cmd = (float(rng.uniform(-0.5, 0.6)), float(rng.uniform(-0.5, 0.6)))
        out.append(None if k % 23 == 22 else cmd)
    return out


def _tick(hw: SimHardware, cmd: tuple[float, float] | None) -> None:
    if cmd is None:
        hw.drive.expire_command()
    else:
        hw.drive.apply(*cmd)
    hw.advance()


def _render(hw: SimHardware) -> tuple:
    return hw.cameras["wide"].read(), hw.cameras["omni"].read()


def _observe(hw: SimHardware, frames: tuple) -> tuple:
    wide, omni = frames
    st = hw.drive.state()
    return (
        hw.tick,
        hw.world.sim_time_ns,
        wide.image.tobytes(),
        omni.image.tobytes(),
        wide.seq,
        omni.seq,
        repr(hw.ground_truth()),
        repr((st.left, st.right, st.health, st.fault, st.engaged, st.stats)),
        hw.drive.command_age_s,
        hw.drive.applied,
    )


def test_a_speculation_undone_leaves_the_same_bits(tmp_path) -> None:
    cmds = _commands(90)
    plain, spec = _hw(tmp_path), _hw(tmp_path)
    with plain, spec:
        want = []
        for c in cmds:
            _tick(plain, c)
            want.append(_observe(plain, _render(plain)))
        got, guess, hits = [], (0.4, 0.4), 0
        for c in cmds:
            # as the hal: step and render tick k+1 on the last command, then check
            snap = spec.save_state()
            spec.drive.apply(*guess)
            spec.step_world()
            frames = _render(spec)
            if c == guess:  # a hit: the frames are tick k+1's
                hits += 1
                spec.discard_state(snap)
                spec.tick += 1
            else:  # a miss: back, and the tick done as without a guess
                spec.restore_state(snap)
                spec.discard_state(snap)
                _tick(spec, c)
                frames = _render(spec)
            if c is not None:
                guess = c
            got.append(_observe(spec, frames))
        ball_moved = want[-1][6] != want[0][6]
    assert 20 < hits < len(cmds) - 10  # both paths taken, many times
    assert ball_moved
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        assert g == w, f"tick {k} differs"


def test_the_drive_state_is_all_saved(tmp_path) -> None:
    """Every attribute of the drive a command, a timeout, a fault or a rearm changes
    is one SimDrive.save_state keeps (a new one would make a restore inexact)."""
    hw = _hw(tmp_path)
    with hw:
        d: SimDrive = hw.drive
        before = {k: repr(v) for k, v in vars(d).items()}
        d.apply(0.3, -0.2)
        hw.advance()
        d.expire_command()
        d.apply(9.0, 0.0)  # clamped
        d.fault("test")
        d.rearm()
        changed = {k for k, v in vars(d).items() if repr(v) != before[k]}
        assert changed <= set(SimDrive.STATE), changed - set(SimDrive.STATE)
        at = ({k: repr(v) for k, v in vars(d).items()}, hw.tick, hw.world.sim_time_ns)
        snap = hw.save_state()
        d.apply(0.1, 0.1)
        hw.advance()
        d.fault("after the snapshot")
        hw.restore_state(snap)
        hw.discard_state(snap)
        assert ({k: repr(v) for k, v in vars(d).items()}, hw.tick, hw.world.sim_time_ns) == at
