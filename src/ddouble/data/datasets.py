"""Datasets of collected trials: the manifest, checksums, and verified loading.

Dataset layout (``DIR``)::

    manifest.json            config, package versions, one entry per trial (spec, its
                             trial hash, file, sha256, content checksum, rows, status)
    trials/<trial_id>.parquet   50 Hz rows of the lockstep log (both states, discrepancy,
                             C_gt / k_gt / sinking / contacts per foot, commands)

Loading verifies every checksum and refuses a corrupt or mismatched dataset with a clear
message.  Collection itself is :mod:`ddouble.runs.collect`.

Three fingerprints, each for one purpose:

* ``trial_hash`` (:func:`trial_hash`): what *defines* a trial — its spec (protocol, kind,
  lead, seed, duration, scenario data) without its cosmetic name; two trials with the same
  hash are the same experiment, whatever they are called or wherever they were collected.
  Model cards keep the hashes of the trials a model saw, so evaluation can refuse them.
* ``content_sha256`` (:func:`content_checksum`): the trial's data, every column except the
  wall-clock timing ones (:func:`is_timing_column`); a re-collection reproduces it.  The
  dataset checksum (:func:`manifest_checksum`) is built from these.
* ``sha256``: the file's bytes, only to detect a corrupt or modified file on load.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "manifest.json"
FORMAT_VERSION = 1


class DatasetError(ValueError):
    """A dataset is missing, corrupt or inconsistent; the message says what and where."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: Name endings of the columns that time a run on the wall clock (loop periods, compute
#: times, wall-clock stamps): kept in the trial files, left out of their content checksum.
TIMING_COLUMN_SUFFIXES = ("_wall_s", "_wall_ms", "_compute_ms", "_loop_dt_ms")
#: Scenario keys that name or describe a trial without changing how it runs.
_COSMETIC_SCENARIO_KEYS = ("name", "description")


def is_timing_column(name: str) -> bool:
    """Whether a trial column times the run on the wall clock (differs between runs)."""
    return name.endswith(TIMING_COLUMN_SUFFIXES)


def trial_hash(spec: dict[str, Any]) -> str:
    """SHA-256 (hex) of the canonical JSON of what defines a trial: its spec
    (:meth:`~ddouble.data.protocols.TrialSpec.to_dict`) without ``trial_id`` and without
    the scenario's name and description."""
    defining = {k: v for k, v in spec.items() if k != "trial_id"}
    if isinstance(defining.get("scenario"), dict):
        defining["scenario"] = {
            k: v for k, v in defining["scenario"].items() if k not in _COSMETIC_SCENARIO_KEYS
        }
    text = json.dumps(defining, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(b"ddouble-trial-v1\n" + text.encode()).hexdigest()


def entry_trial_hash(entry: dict[str, Any]) -> str:
    """The trial hash of a manifest entry (stored, or computed from its spec)."""
    return entry.get("trial_hash") or trial_hash(entry.get("spec", {}))


def content_checksum(table) -> str:
    """SHA-256 (hex) of a trial table's data: names, types and values of every column
    except the timing ones (:func:`is_timing_column`), in order; file metadata is not part
    of it."""
    h = hashlib.sha256(b"ddouble-trial-content-v1\n")
    for name in table.column_names:
        if is_timing_column(name):
            continue
        col = table.column(name)
        h.update(f"{name}:{col.type}:{len(col)}\n".encode())
        values = col.to_numpy()
        if values.dtype == object:
            h.update(json.dumps(values.tolist(), default=str).encode())
        else:
            h.update(np.ascontiguousarray(values).tobytes())
    return h.hexdigest()


def content_checksum_file(path: Path) -> str:
    """:func:`content_checksum` of a trial file."""
    return content_checksum(pq.read_table(path))


def manifest_checksum(manifest: dict[str, Any]) -> str:
    """A checksum of a dataset: its trials' hashes and content checksums, in order.

    It does not depend on the wall-clock timing columns, so a re-collection of the same
    protocol gives the same checksum.  (Old manifests without content checksums: the trial
    files' checksums, as before.)"""
    h = hashlib.sha256()
    for e in manifest["trials"]:
        if "content_sha256" in e:
            h.update(f"{e['trial_id']}:{entry_trial_hash(e)}:{e['content_sha256']}\n".encode())
        else:
            h.update(f"{e['trial_id']}:{e.get('sha256', '')}\n".encode())
    return h.hexdigest()


@dataclass
class Dataset:
    """A verified dataset: its manifest and the path of each trial file."""

    root: Path
    manifest: dict[str, Any]

    @property
    def trials(self) -> list[dict[str, Any]]:
        return [e for e in self.manifest["trials"] if e.get("status") == "ok"]

    def table(self, trial_id: str):
        entry = next((e for e in self.trials if e["trial_id"] == trial_id), None)
        if entry is None:
            raise DatasetError(f"no trial {trial_id!r} in {self.root}")
        try:
            return pq.read_table(self.root / entry["file"])
        except (pa.ArrowInvalid, OSError) as exc:
            raise DatasetError(
                f"{self.root}: trial file {entry['file']} is not readable Parquet ({exc}); "
                "recollect it (`ddouble collect` resumes and redoes it)"
            ) from exc

    @property
    def checksum(self) -> str:
        return manifest_checksum(self.manifest)


def check_manifest(manifest: Any, path: Path) -> None:
    """Refuse a manifest (parsed JSON) that is not shaped like one: an object whose
    ``config`` is an object and whose ``trials`` is a list of objects (a :class:`DatasetError`
    naming ``path``)."""
    if not isinstance(manifest, dict):
        raise DatasetError(
            f"{path} is not a dataset manifest (a JSON object, not {manifest!r:.40})"
        )
    if not isinstance(manifest.get("config", {}), dict):
        raise DatasetError(f"{path}: 'config' must be an object")
    trials = manifest.get("trials", [])
    if not isinstance(trials, list) or not all(isinstance(e, dict) for e in trials):
        raise DatasetError(f"{path}: 'trials' must be a list of trial entries (objects)")


def load_dataset(root: str | Path, verify: bool = True) -> Dataset:
    """Open a dataset, verifying its manifest and every file's checksum.

    Raises:
        DatasetError: missing folder/manifest, bad JSON, missing or corrupt trial file.
    """
    root = Path(root)
    path = root / MANIFEST
    if not path.is_file():
        raise DatasetError(
            f"{root} is not a dataset: {MANIFEST} not found "
            "(collect one with `ddouble collect --out DIR`)"
        )
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path} is corrupt (not JSON: {exc})") from exc
    check_manifest(manifest, path)
    if manifest.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format version {manifest.get('format_version')} "
            f"(this ddouble reads {FORMAT_VERSION})"
        )
    ok = [e for e in manifest.get("trials", []) if e.get("status") == "ok"]
    if not ok:
        raise DatasetError(f"{root} holds no successfully collected trial")
    for i, e in enumerate(ok):
        keys = ("trial_id", "file", "sha256") if verify else ("trial_id", "file")
        lacking = [k for k in keys if not isinstance(e.get(k), str)]
        if lacking:
            raise DatasetError(f"{path}: trial entry {i} has no {lacking[0]!r} (text)")
    if verify:
        for e in ok:
            f = root / e["file"]
            if not f.is_file():
                raise DatasetError(f"{root}: trial file {e['file']} is missing")
            if sha256_file(f) != e["sha256"]:
                raise DatasetError(
                    f"{root}: trial file {e['file']} is corrupt or was modified "
                    "(checksum mismatch); recollect it (`ddouble collect` "
                    "resumes and redoes it)"
                )
    return Dataset(root, manifest)
