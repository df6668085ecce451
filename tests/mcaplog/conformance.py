"""Rebuild the MCAP conformance files from their JSON (test helper).

The conformance ``.mcap`` files on this machine are Git LFS pointers (text naming the
real file's sha256 and size), not the files. Each ``X.json`` lists the records of
``X.mcap`` and the writer features of its variant, so the file can be rebuilt with the
``mcap`` library's writer; the rebuild is the genuine file when its sha256 equals the
pointer's. The ``pad`` variants (extra bytes inside records) cannot be made by that
writer: they are rebuilt without padding (and ``sha_matches`` says False).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Header, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, IndexType, Writer


def _conformance_dir() -> Path:
    """``shared/`` lies beside the checkout (a CI clone gets a copy there too);
    STRATA_MCAP_CONFORMANCE overrides."""
    env = os.environ.get("STRATA_MCAP_CONFORMANCE")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parents[3] / "shared" / "external" / "mcap-conformance"
    return beside if beside.is_dir() else Path("/work/shared/external/mcap-conformance")


CONFORMANCE_DIR = _conformance_dir()


def _value(klass: type[McapRecord], name: str, value: Any) -> Any:
    kind = klass.__dataclass_fields__[name].type
    if kind in (int, "int"):
        return int(value)
    if kind in (bytes, "bytes"):
        return bytes(int(v) for v in value)
    if "Dict[int, int]" in str(kind):
        return {int(k): int(v) for k, v in value.items()}
    return value


def records_of(spec: dict[str, Any]) -> list[McapRecord]:
    by_name = {c.__name__: c for c in McapRecord.__subclasses__()}
    out = []
    for r in spec["records"]:
        klass = by_name[r["type"]]
        out.append(klass(**{k: _value(klass, k, v) for k, v in r["fields"]}))
    return out


def expected_counts(spec: dict[str, Any]) -> dict[int, int]:
    """Messages per channel id, as the JSON lists them."""
    counts: dict[int, int] = {}
    for r in spec["records"]:
        if r["type"] == "Message":
            cid = int(dict(r["fields"])["channel_id"])
            counts[cid] = counts.get(cid, 0) + 1
    return counts


def rebuild(spec: dict[str, Any]) -> bytes:
    features = set(spec["meta"]["variant"]["features"])
    index = IndexType.NONE
    for flag, kind in (
        ("ax", IndexType.ATTACHMENT),
        ("chx", IndexType.CHUNK),
        ("mx", IndexType.MESSAGE),
        ("mdx", IndexType.METADATA),
    ):
        if flag in features:
            index |= kind
    out = io.BytesIO()
    w = Writer(
        out,
        index_types=index,
        compression=CompressionType.NONE,
        repeat_channels="rch" in features,
        repeat_schemas="rsh" in features,
        use_chunking="ch" in features,
        use_statistics="st" in features,
        use_summary_offsets="sum" in features,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    topics: set[str] = set()
    schemas: set[str] = set()
    for r in records_of(spec):
        if isinstance(r, Header):
            w.start(r.profile, r.library)
        elif isinstance(r, Schema) and r.name not in schemas:
            schemas.add(r.name)
            w.register_schema(r.name, r.encoding, r.data)
        elif isinstance(r, Channel) and r.topic not in topics:
            topics.add(r.topic)
            w.register_channel(r.topic, r.message_encoding, r.schema_id, r.metadata)
        elif isinstance(r, Message):
            w.add_message(r.channel_id, r.log_time, r.data, r.publish_time, r.sequence)
        elif isinstance(r, Attachment):
            w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        elif isinstance(r, Metadata):
            w.add_metadata(r.name, r.metadata)
    w.finish()
    return out.getvalue()


def pointer_sha256(mcap_path: Path) -> str | None:
    text = mcap_path.read_bytes()
    if not text.startswith(b"version https://git-lfs"):
        return None
    for line in text.decode().splitlines():
        if line.startswith("oid sha256:"):
            return line.split(":", 1)[1].strip()
    return None


def materialize(dest: Path) -> list[tuple[Path, dict[str, Any], bool]]:
    """Write every conformance file under ``dest``; return (path, json, sha matches)."""
    out = []
    for js in sorted(CONFORMANCE_DIR.glob("*/*.json")):
        spec = json.loads(js.read_text())
        src = js.with_suffix(".mcap")
        target = dest / js.parent.name / src.name
        target.parent.mkdir(parents=True, exist_ok=True)
        sha = pointer_sha256(src) if src.exists() else None
        if sha is None and src.exists():
            data = src.read_bytes()  # a real file (LFS content present): use it as is
            match = True
        else:
            data = rebuild(spec)
            match = hashlib.sha256(data).hexdigest() == sha
        target.write_bytes(data)
        out.append((target, spec, match))
    return out
