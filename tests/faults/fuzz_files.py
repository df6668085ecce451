"""Mutation fuzzing of what Strata reads from outside: messages, MCAP logs, hierarchies.

Seeds are real: messages encoded by :mod:`controller.messages`, logs written by
:class:`~controller.mcaplog.writer.LogWriter` (zstd, lz4 and uncompressed chunks),
hierarchy files written by :func:`controller.learning.store.save`. Each case is one
mutation of a seed (:func:`mutate`: bit flips, interesting bytes, truncation, splices of
two seeds, deleted or duplicated ranges, and corrupted length fields at the offsets
the seed's format keeps them), or for hierarchies also a structured one (a header field
given another JSON value, an array of another dtype or shape, NaN/inf in Q, an npy
header declaring 2**40 elements) written into a valid zip, so the checks past the zip's
CRCs are reached.

:func:`run_kind` runs ``n`` cases of one kind and returns outcome -> count, where the
outcome is ``accepted`` or the exception's type name. Every case runs under an interval
timer (``case_timeout_s``): a case that hangs is reported as ``TIMEOUT`` instead of
blocking the suite. Run as ``python -m tests.faults.fuzz_files KIND N SEED`` it prints
the counts as JSON (the test runs the kinds as child processes, one per core, each
under an address-space limit so an absurd allocation fails fast as MemoryError).
"""

from __future__ import annotations

import io
import json
import logging
import random
import re
import resource
import signal
import struct
import sys
import time
import traceback
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from controller import messages
from hal.errors import StrataError

KINDS = ("messages", "mcap", "hierarchy")

INTERESTING_INTS = (0, 1, 2, 7, 8, 0x7F, 0x80, 0xFF, 0xFFFF, 2**31 - 1, 2**31, 2**32 - 1)
INTERESTING_INTS += (2**40, 2**62, 2**63 - 1, 2**64 - 1)


class CaseTimeout(BaseException):  # noqa: N818 - not an Exception: nothing may swallow it
    """A case ran past its time bound."""


# -- mutation -----------------------------------------------------------------------------
def mutate(rng: random.Random, data: bytes, other: bytes, length_fields: list[int]) -> bytes:
    """One random mutation of ``data``; ``other`` is a second seed for splices and
    ``length_fields`` the offsets of the seed's little-endian length fields."""
    b = bytearray(data)
    other = other or data
    op = rng.randrange(9)
    if not b:
        return bytes(rng.randbytes(rng.randrange(1, 64)))
    if op == 0:  # bit flips
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif op == 1:  # interesting bytes
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.choice((0x00, 0xFF, 0x7F, 0x80, 0x01))
    elif op == 2:  # truncation
        b = b[: rng.randrange(len(b))]
    elif op == 3:  # splice: our head, the other's tail
        b = b[: rng.randrange(len(b))] + other[rng.randrange(len(other)) :]
    elif op == 4:  # delete a range
        i = rng.randrange(len(b))
        del b[i : i + rng.randint(1, 64)]
    elif op == 5:  # duplicate a range
        i = rng.randrange(len(b))
        b[i:i] = b[i : i + rng.randint(1, 64)]
    elif op == 6:  # random bytes over a range
        i = rng.randrange(len(b))
        n = rng.randint(1, 16)
        b[i : i + n] = rng.randbytes(n)
    else:  # a length field set to an interesting value (ops 7 and 8: the most telling)
        if length_fields:
            at = rng.choice(length_fields)
            width = rng.choice((1, 2, 4, 8))
            v = rng.choice(INTERESTING_INTS + (len(b), len(b) - at, rng.getrandbits(32)))
            b[at : at + width] = (v % (1 << (8 * width))).to_bytes(width, "little")
        else:
            b[rng.randrange(len(b))] ^= 0xFF
    return bytes(b)


# -- messages -------------------------------------------------------------------------------
def message_seeds() -> list[tuple[str, bytes]]:
    """(topic, payload) of one real, filled-in message per Strata topic."""
    cls = {c.DESCRIPTOR.name: c for c in messages.TOPICS.values()}
    g = cls["VisionGoal"](tick=12, stamp_ns=1_800_000_000_000_000_000, process_ms=1.5)
    for name in ("goal_wide", "goal_omni", "ball_wide", "ball_omni"):
        blob = getattr(g, name)
        blob.visible, blob.u, blob.v, blob.area_px = True, 0.25, 0.75, 40.0
    st = cls["WheelState"](tick=3, stamp_ns=5, health="ok", engaged=True, bus="sim")
    st.left.torque_nm, st.right.velocity_rad_s, st.commands = 0.1, 2.0, 9
    pose = cls["SimPose"](tick=4, sim_time_ns=80_000_000)
    pose.robot.x, pose.ball.y, pose.goal.yaw = 0.5, -0.2, 3.0
    act = cls["Activations"](tick=5, stamp_ns=6, mode="explore")
    lay = act.layers.add(layer=0, active_module=2, q_active=0.5, target_module=1)
    lay.goal_activation.extend([0.1, 0.9, 0.0])
    img = messages.image_message(np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3), 7, "wide")
    by_type: dict[str, Any] = {
        "VisionGoal": g,
        "WheelCommand": cls["WheelCommand"](
            tick=3, stamp_ns=9, left=0.25, right=-0.5, source="explorer"
        ),
        "WheelState": st,
        "SimPose": pose,
        "Clock": cls["Clock"](tick=1, sim_time_ns=2, period_ns=20_000_000, lockstep=True),
        "Activations": act,
        "LearnerEvent": cls["LearnerEvent"](
            tick=2, kind="add", layer=0, module=1, state=40, detail_json='{"a": 1}'
        ),
        "RawImage": img,
    }
    out = []
    for topic, t in sorted(messages.TOPICS.items()):
        out.append((topic, messages.encode(by_type[t.DESCRIPTOR.name])))
    return out


def _varint_offsets(data: bytes) -> list[int]:
    # a protobuf's tags and lengths are varints: every byte can be one; all are candidates
    return list(range(len(data)))


# -- MCAP logs --------------------------------------------------------------------------------
def write_seed_logs(folder: Path) -> list[Path]:
    """Three small real logs (zstd, lz4, no compression), several chunks each."""
    from controller.config import load_config
    from controller.mcaplog.writer import LogWriter

    cfg = load_config(seed=5)
    robot = cfg.robot.id
    paths = []
    for comp in ("zstd", "lz4", "none"):
        p = folder / f"seed-{comp}.mcap"
        with LogWriter(p, config=cfg, seed=5, queue_size=0, chunk_size=400, compression=comp) as w:
            ch = {}
            for topic in ("vision/goal", "wheels/command"):
                s = messages.schema_of(messages.TOPICS[topic])
                ch[topic] = w.add_channel(
                    messages.key(robot, topic), s.name, s.encoding, s.data, s.message_encoding
                )
            w.add_attachment("note.txt", "text/plain", b"seed", 1, 1)
            for t in range(12):
                stamp = 1_800_000_000_000_000_000 + t * 20_000_000
                g = messages.VisionGoal(tick=t, stamp_ns=stamp)
                g.goal_wide.visible, g.goal_wide.u, g.goal_wide.v = True, 0.5, 0.5
                w.write(ch["vision/goal"], messages.encode(g), stamp, stamp, t)
                c = messages.WheelCommand(tick=t, stamp_ns=stamp, left=0.1, source="explorer")
                w.write(ch["wheels/command"], messages.encode(c), stamp + 1, stamp, t)
        paths.append(p)
    return paths


def mcap_length_fields(data: bytes) -> list[int]:
    """Offsets of every top-level record's 8-byte length, and of each chunk's fields
    (uncompressed size, CRC, compression string length, records length)."""
    out = []
    at = 8
    while at + 9 <= len(data):
        op = data[at]
        (n,) = struct.unpack_from("<Q", data, at + 1)
        out.append(at + 1)
        if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
            body = at + 9
            out += [body, body + 8, body + 16, body + 24, body + 28]
            (clen,) = struct.unpack_from("<I", data, body + 28)
            out.append(body + 32 + clen)
        if at + 9 + n > len(data):
            break
        at += 9 + n
    return out


#: the paths a user reaches with a log after ``strata log info``, and their weights:
#: iter_decoded costs ~11 ms a file (it builds the protobuf classes from the schemas)
#: against 1-4 ms for the others, so it gets fewer cases to keep the suite in budget
MCAP_PATHS = {"scan": 3, "counts": 2, "metadata": 2, "raw": 3, "decoded": 1, "recover": 3}


def mcap_case(data: bytes, work: Path, path: str) -> None:
    """``strata log info`` (the summary) then one deeper path of ``MCAP_PATHS``."""
    from controller.mcaplog.info import describe
    from controller.mcaplog.reader import channel_counts, iter_decoded, iter_raw, run_metadata
    from controller.mcaplog.recover import recover

    p = work / "case.mcap"
    p.write_bytes(data)
    steps: dict[str, Callable[[], object]] = {
        "scan": lambda: describe(p, scan_all=True),
        "counts": lambda: channel_counts(p),
        "metadata": lambda: run_metadata(p),
        "raw": lambda: sum(1 for _ in iter_raw(p)),
        "decoded": lambda: sum(1 for _ in iter_decoded(p)),
        "recover": lambda: recover(p, work / "out.mcap"),
    }
    try:
        describe(p)
    except StrataError:
        pass  # info refused it: the deeper path must refuse it too, or read what it can
    steps[path]()


# -- hierarchy files --------------------------------------------------------------------------
def write_seed_hierarchy(folder: Path) -> Path:
    """A real two-layer hierarchy with stored transitions, saved by ``store.save``."""
    from controller.learning.config import LearningConfig
    from controller.learning.hierarchy import Hierarchy
    from controller.learning.layer import Layer
    from controller.learning.store import save
    from controller.learning.transitions import Transitions

    rng = np.random.default_rng(3)
    cfg = LearningConfig()
    h = Hierarchy(cfg, 18, 9)
    L0 = Layer(18, 9, cfg.layer(0), 0)
    for goal in (2, 7, 11):
        L0.add_module(goal)
    L0.Q = rng.normal(size=L0.Q.shape)
    L1 = Layer(3, 3, cfg.layer(1), 1)
    L1.add_module(1)
    L1.Q = rng.normal(size=L1.Q.shape)
    h.layers += [L0, L1]
    n = 6
    h.data.append(
        Transitions(
            rng.integers(0, 18, (n, 2)),
            rng.random((n, 2)),
            rng.integers(0, 9, (n, 1)),
            np.ones((n, 1)),
            rng.integers(0, 18, (n, 2)),
            rng.random((n, 2)),
            np.full((n, 1), -1, dtype=np.int64),
            np.full(n, 0.02),
        )
    )
    return save(h, folder / "seed.npz")


def zip_length_fields(data: bytes) -> list[int]:
    """Offsets of the zip headers' sizes, name lengths and offsets, and of the npy
    headers' length and shape text."""
    out = []
    i = data.find(b"PK")
    while i >= 0:
        sig = data[i : i + 4]
        if sig == b"PK\x03\x04":
            out += [i + 14, i + 18, i + 22, i + 26, i + 28]
        elif sig == b"PK\x01\x02":
            out += [i + 16, i + 20, i + 24, i + 28, i + 30, i + 42]
        elif sig == b"PK\x05\x06":
            out += [i + 8, i + 10, i + 12, i + 16]
        i = data.find(b"PK", i + 2)
    j = data.find(b"\x93NUMPY")
    while j >= 0:
        out.append(j + 8)
        k = data.find(b"'shape': (", j)
        if k >= 0:
            out.append(k + 10)
        j = data.find(b"\x93NUMPY", j + 6)
    return out


_JSON_VALUES: tuple[Any, ...] = ("81", -1, 0, 2**40, 1.5, None, True, [], {}, [1], "x", 1e308)


def structured_hierarchy(rng: random.Random, seed: dict[str, np.ndarray]) -> bytes:
    """A valid zip whose content is wrong: a header field, an array's dtype, shape or
    values, or an npy header declaring 2**40 elements."""
    arrays = dict(seed)
    header = json.loads(str(arrays["header"]))
    op = rng.randrange(6)
    big_member: str | None = None
    if op == 0:  # a header field gets another JSON value
        paths: list[tuple[Any, Any]] = [(header, k) for k in header]
        paths += [(m, k) for m in header["layers"] for k in m]
        paths += [(header["config"], k) for k in header["config"]]
        obj, k = rng.choice(paths)
        obj[k] = rng.choice(_JSON_VALUES)
    elif op == 1:  # a field removed
        obj, k = rng.choice([(header, k) for k in header] + [(header["layers"][0], "n_states")])
        del obj[k]
    elif op == 2:  # an array of another dtype
        name = rng.choice(sorted(a for a in arrays if a != "header"))
        arrays[name] = arrays[name].astype(rng.choice(("U8", "f4", "i1", "u8", "?", "c16")))
    elif op == 3:  # an array of another shape
        name = rng.choice(sorted(a for a in arrays if a != "header"))
        a = arrays[name]
        arrays[name] = rng.choice((a.ravel(), a[:0], np.stack([a, a]), a.reshape(-1)[:1]))
    elif op == 4:  # non-finite or out-of-range values
        name = rng.choice(sorted(a for a in arrays if a != "header"))
        a = arrays[name].copy()
        if a.size:
            if a.dtype.kind == "f":
                a.flat[rng.randrange(a.size)] = rng.choice((np.nan, np.inf, -np.inf, 1e308))
            else:
                a.flat[rng.randrange(a.size)] = rng.choice((-2, -1, 10**6, 2**62))
        arrays[name] = a
    else:  # an npy header declaring 2**40 elements (8 TiB of float64)
        big_member = rng.choice(sorted(a for a in arrays if a != "header"))
    if op in (0, 1):
        arrays["header"] = np.array(json.dumps(header))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, a in arrays.items():
            data = _npy(a) if a is not seed[name] else _npy_cached(seed, name)
            if name == big_member:
                data = _declare_huge(data)
            zf.writestr(name + ".npy", data)
    return buf.getvalue()


def _npy(a: np.ndarray) -> bytes:
    raw = io.BytesIO()
    np.lib.format.write_array(raw, a, allow_pickle=False)
    return raw.getvalue()


_NPY_CACHE: dict[tuple[int, str], bytes] = {}


def _npy_cached(seed: dict[str, np.ndarray], name: str) -> bytes:
    key = (id(seed), name)
    if key not in _NPY_CACHE:
        _NPY_CACHE[key] = _npy(seed[name])
    return _NPY_CACHE[key]


def _declare_huge(npy: bytes) -> bytes:
    """The same npy member with its header's shape set to (1024, 1024, 1048576), the
    header kept at its length (numpy pads it with spaces)."""
    (hlen,) = struct.unpack_from("<H", npy, 8)
    text = npy[10 : 10 + hlen].decode("latin1")
    new = re.sub(r"'shape': \([^)]*\)", "'shape': (1024, 1024, 1048576)", text).rstrip()
    if len(new) + 1 > hlen:
        return npy
    new = new.ljust(hlen - 1) + "\n"
    return npy[:10] + new.encode("latin1") + npy[10 + hlen :]


def hierarchy_case(data: bytes, work: Path) -> None:
    from controller.learning.store import load

    p = work / "case.npz"
    p.write_bytes(data)
    h = load(p)
    # an accepted file must be usable: every Q finite, every goal a state of its layer
    for L in h.layers:
        assert np.isfinite(L.Q).all()
        assert L.Q.shape == (L.n_modules, L.n_states, L.n_actions)


# -- running ----------------------------------------------------------------------------------
def _alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout


def run_kind(
    kind: str, n: int, seed: int, work: Path, case_timeout_s: float = 30.0
) -> dict[str, Any]:
    """Run ``n`` cases of ``kind``; returns ``{"counts": {outcome: n}, "seconds": s,
    "examples": {outcome: first message}}``."""
    rng = random.Random(seed)
    work.mkdir(parents=True, exist_ok=True)
    per_path: Counter[str] = Counter()
    if kind == "messages":
        seeds = message_seeds()

        def make() -> Callable[[], None]:
            topic, data = rng.choice(seeds)
            _, other = rng.choice(seeds)
            m = mutate(rng, data, other, _varint_offsets(data))
            if rng.random() < 0.1:  # the envelope too
                env = mutate(rng, messages.pack_envelope(3, 4), b"", list(range(16)))
                return lambda: (messages.unpack_envelope(env), messages.decode(topic, m))
            return lambda: messages.decode(topic, m)
    elif kind == "mcap":
        logs = [p.read_bytes() for p in write_seed_logs(work)]
        fields = [mcap_length_fields(d) for d in logs]

        names, weights = list(MCAP_PATHS), list(MCAP_PATHS.values())

        def make() -> Callable[[], None]:
            i = rng.randrange(len(logs))
            m = mutate(rng, logs[i], rng.choice(logs), fields[i])
            path = rng.choices(names, weights)[0]
            per_path[path] += 1
            return lambda: mcap_case(m, work, path)
    elif kind == "hierarchy":
        seed_path = write_seed_hierarchy(work)
        data = seed_path.read_bytes()
        with np.load(seed_path, allow_pickle=False) as z:
            seed_arrays = {k: z[k] for k in z.files}
        fields = zip_length_fields(data)

        def make() -> Callable[[], None]:
            if rng.random() < 0.5:
                m = mutate(rng, data, data, fields)
            else:
                m = structured_hierarchy(rng, seed_arrays)
            return lambda: hierarchy_case(m, work)
    else:
        raise ValueError(f"unknown kind {kind!r}; one of {KINDS}")
    counts: Counter[str] = Counter()
    examples: dict[str, str] = {}
    old = signal.signal(signal.SIGALRM, _alarm)
    t0 = time.monotonic()
    try:
        for _ in range(n):
            case = make()
            signal.setitimer(signal.ITIMER_REAL, case_timeout_s)
            try:
                case()
                outcome, text = "accepted", ""
            except CaseTimeout:
                outcome, text = "TIMEOUT", f"a case ran past {case_timeout_s} s"
            except BaseException as e:  # noqa: BLE001 - classifying every outcome
                if isinstance(e, KeyboardInterrupt):
                    raise
                outcome, text = type(e).__name__, str(e)[:300]
                if not isinstance(e, StrataError):
                    outcome = f"FOREIGN:{outcome}"
                    tb = traceback.extract_tb(e.__traceback__)
                    text += " at " + " <- ".join(
                        f"{Path(fr.filename).name}:{fr.lineno}" for fr in reversed(tb[-4:])
                    )
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            counts[outcome] += 1
            examples.setdefault(outcome, text)
    finally:
        signal.signal(signal.SIGALRM, old)
    return {
        "counts": dict(counts),
        "seconds": time.monotonic() - t0,
        "examples": examples,
        "paths": dict(per_path),
    }


def main(argv: list[str]) -> int:
    kind, n, seed, work = argv[0], int(argv[1]), int(argv[2]), Path(argv[3])
    # an absurd allocation fails fast (MemoryError, reported FOREIGN) instead of swapping
    logging.disable(logging.WARNING)  # recover's "chunk lost" lines, thousands of them
    limit = 3 * 2**30
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    print(json.dumps(run_kind(kind, n, seed, work)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
