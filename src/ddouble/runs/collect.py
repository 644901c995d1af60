"""``ddouble collect``: run a protocol's trials in lockstep, in parallel, into a dataset.

Dataset layout (``DIR``)::

    manifest.json            config, package versions, one entry per trial (spec, its
                             trial hash, file, sha256, content checksum, rows, status)
    trials/<trial_id>.parquet   50 Hz rows of the lockstep log (both states, discrepancy,
                             C_gt / k_gt / sinking / contacts per foot, commands)

Collection is resumable (a trial whose file matches its manifest checksum and whose trial
hash matches the protocol's is skipped), a
failed trial is retried once and then reported (never silently dropped), and loading
verifies every checksum and refuses a corrupt or mismatched dataset with a clear message.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import platform
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from ddouble import numerics
from ddouble.data.benchmark_suite import (
    benchmark_protocol,
    engine_of,
    is_benchmark_protocol,
    real_backend_of,
)
from ddouble.data.datasets import (
    FORMAT_VERSION,
    MANIFEST,
    DatasetError,
    check_manifest,
    content_checksum_file,
    entry_trial_hash,
    sha256_file,
    trial_hash,
)
from ddouble.data.protocols import TrialSpec, make_protocol
from ddouble.io.config import check
from ddouble.io.files import written_whole


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("ddouble", "numpy", "pybullet", "pin", "daqp", "pyarrow", "torch"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    out["numerics"] = numerics.fingerprint()
    out["cpu"] = numerics.cpu_model()
    return out


def run_trial(spec_dict: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Run one trial (in a worker) and write its Parquet file; return its manifest entry."""
    from ddouble.double.lockstep import LockstepConfig, run_lockstep

    spec = TrialSpec(**spec_dict)
    t0 = time.monotonic()
    backend = real_backend_of(spec.protocol)  # MuJoCo only for the benchmark's own protocol
    result = run_lockstep(
        LockstepConfig(
            scenario=spec.build(),
            real_backend=backend,
            imperfect=True,
            seed=spec.seed,
            duration_s=spec.duration_s,
            imperfection_overrides=spec.dynamics,
        )
    )
    path = Path(out_dir) / "trials" / f"{spec.trial_id}.parquet"
    meta = {"trial": json.dumps(spec.to_dict()), "format_version": str(FORMAT_VERSION)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with written_whole(path) as tmp:
        result.log.write(tmp, meta)
    return {
        "trial_id": spec.trial_id,
        "file": f"trials/{spec.trial_id}.parquet",
        "sha256": sha256_file(path),
        "trial_hash": trial_hash(spec.to_dict()),
        "content_sha256": content_checksum_file(path),
        "rows": len(result.log),
        "real_fell": result.real_fell,
        "wall_s": time.monotonic() - t0,
        "status": "ok",
        "spec": spec.to_dict(),
    }


def _failed_entry(spec: dict[str, Any], error: str, attempts: int) -> dict[str, Any]:
    """The manifest entry of a trial that failed ``attempts`` times (last error kept)."""
    return {
        "trial_id": spec["trial_id"],
        "status": "failed",
        "error": error,
        "attempts": attempts,
        "spec": spec,
    }


def _run_safely(args: tuple[dict[str, Any], str]) -> dict[str, Any]:
    """Run one trial, retrying it once; a failure becomes a ``failed`` entry, never a raise."""
    spec, out = args
    error = ""
    for attempt in (1, 2):
        try:
            entry = run_trial(spec, out)
            entry["attempts"] = attempt
            return entry
        except Exception:  # a trial must never take the collection down
            error = traceback.format_exc(limit=5)
    return _failed_entry(spec, error, 2)


def _run_remote(spec: dict[str, Any]) -> tuple[dict[str, Any], bytes | None]:
    """Run one trial on a Ray worker; return its entry and the bytes of its Parquet file.

    The trial is written to a scratch folder on the worker's machine and its bytes travel
    back to the driver, which writes them into the dataset: a cluster's nodes need not share
    the dataset folder.
    """
    with tempfile.TemporaryDirectory(prefix="ddouble-trial-") as scratch:
        (Path(scratch) / "trials").mkdir()
        entry = _run_safely((spec, scratch))
        data = (Path(scratch) / entry["file"]).read_bytes() if entry["status"] == "ok" else None
    return entry, data


@dataclass(frozen=True, kw_only=True)
class CollectConfig:
    """Collection settings.

    Attributes:
        protocol: a training protocol (``paper``, ``randomized``, ``rigid``) or
            ``benchmark``.
        out_dir: dataset folder.
        trials: number of trials (randomized; the paper protocol has 40).
        workers: parallel worker processes (0: all cores).
        seed: protocol seed.
        ray_address: hand the trials to a Ray cluster ("auto" starts a local one).
        real_backend: the real side, ``sim`` (PyBullet with imperfections) or ``mujoco`` —
            MuJoCo is held out for the benchmark (``protocol="benchmark"``): a training
            protocol refuses it.
        max_duration_s: benchmark only: cut every trial to at most this long (a quick
            subset for tests; the trials' hashes change with it, so it is never the suite).
        randomize_dynamics: training protocols only: draw the real robot's dynamics per
            trial (:func:`~ddouble.data.protocols.randomize_dynamics`).
    """

    protocol: str = "paper"
    out_dir: str = "data/paper"
    trials: int | None = None
    workers: int = 0
    seed: int = 0
    ray_address: str | None = None
    real_backend: str = "sim"
    max_duration_s: float | None = None
    randomize_dynamics: bool = False

    def __post_init__(self) -> None:
        check(
            self.trials is None or (isinstance(self.trials, int) and self.trials >= 1),
            self,
            "trials",
            "None or an integer ≥ 1",
            self.trials,
        )
        check(
            isinstance(self.workers, int) and self.workers >= 0,
            self,
            "workers",
            "an integer ≥ 0 (0: all cores)",
            self.workers,
        )
        check(
            isinstance(self.randomize_dynamics, bool),
            self,
            "randomize_dynamics",
            "a bool",
            self.randomize_dynamics,
        )


def protocol_specs(cfg: CollectConfig) -> list[TrialSpec]:
    """The trials a collection runs: a training protocol's (PyBullet real side only) or the
    held-out benchmark's (:mod:`ddouble.data.benchmark_suite`, either real side).

    Raises:
        ValueError: a training protocol with a real side other than ``sim``.
    """
    if is_benchmark_protocol(cfg.protocol):
        engine = engine_of(cfg.protocol, cfg.real_backend)
        if cfg.randomize_dynamics:
            raise ValueError("the benchmark's dynamics are frozen: no --randomize-dynamics")
        return benchmark_protocol(engine, cfg.trials, cfg.max_duration_s)
    if cfg.max_duration_s is not None:
        raise ValueError("max_duration_s is for benchmark subsets only")
    if cfg.real_backend != "sim":
        raise ValueError(
            f"the {cfg.real_backend} real side is held out for the benchmark "
            f"(--protocol benchmark); training protocol {cfg.protocol!r} collects on sim only"
        )
    return make_protocol(cfg.protocol, cfg.trials, cfg.seed, dynamics=cfg.randomize_dynamics)


def collect(
    cfg: CollectConfig, on_progress: Callable[[int, int, str], None] | None = None
) -> dict[str, Any]:
    """Collect (or resume) a dataset; return the manifest."""
    specs = protocol_specs(cfg)
    out = Path(cfg.out_dir)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    manifest_path = out / MANIFEST
    previous: dict[str, Any] = {}
    if manifest_path.exists():
        try:
            previous = json.loads(manifest_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(
                f"{manifest_path} is not valid JSON ({exc}); remove it to recollect"
            ) from exc
        check_manifest(previous, manifest_path)
        before = previous.get("config", {})
        backend = real_backend_of(specs[0].protocol) if specs else cfg.real_backend
        if (
            before.get("protocol") not in (None, cfg.protocol)
            or before.get("seed") not in (None, cfg.seed)
            or bool(before.get("randomize_dynamics", False)) != cfg.randomize_dynamics
            or before.get("real_backend", "sim") != backend
        ):
            raise DatasetError(
                f"{out} holds a different collection ({previous.get('config')}); "
                "use another --out folder"
            )
    done = {}
    wanted = {s.trial_id: trial_hash(s.to_dict()) for s in specs}
    for entry in previous.get("trials", []):
        path = out / str(entry.get("file", ""))
        if (
            entry.get("status") == "ok"
            and path.is_file()
            and sha256_file(path) == entry.get("sha256")
            and "content_sha256" in entry
            and entry_trial_hash(entry) == wanted.get(entry.get("trial_id"))
        ):
            done[entry["trial_id"]] = entry
    todo = [s for s in specs if s.trial_id not in done]
    entries = dict(done)
    t0 = time.monotonic()
    if on_progress:
        on_progress(len(done), len(specs), "resumed" if done else "")
    jobs = [(s.to_dict(), str(out)) for s in todo]
    for entry in _execute(jobs, cfg):
        entries[entry["trial_id"]] = entry
        _write_manifest(manifest_path, cfg, specs, entries, time.monotonic() - t0)
        if on_progress:
            on_progress(len(entries), len(specs), f"{entry['trial_id']}: {entry['status']}")
    manifest = _write_manifest(manifest_path, cfg, specs, entries, time.monotonic() - t0)
    # What this call did (not stored: the manifest describes the dataset, not one call).
    return {**manifest, "trials_found": len(done), "trials_run": len(todo)}


def _execute(
    jobs: list[tuple[dict[str, Any], str]], cfg: CollectConfig
) -> Iterator[dict[str, Any]]:
    """Run the jobs (serially, in a process pool or on Ray); yield entries as they finish."""
    if not jobs:
        return
    if cfg.ray_address:
        yield from _execute_ray(jobs, cfg)
        return
    workers = cfg.workers or mp.cpu_count()
    if workers <= 1:
        for job in jobs:
            yield _run_safely(job)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(jobs)), maxtasksperchild=20) as pool:
        yield from pool.imap_unordered(_run_safely, jobs)


#: Times Ray reruns a trial whose worker process died (crash, OOM kill, lost node); a
#: trial that raises is retried in the worker by ``_run_safely`` instead.
RAY_SYSTEM_RETRIES = 1


def _execute_ray(
    jobs: list[tuple[dict[str, Any], str]], cfg: CollectConfig
) -> Iterator[dict[str, Any]]:
    """Run the jobs as Ray tasks; yield entries as they finish, like the process pool.

    ``cfg.ray_address == "auto"`` starts a private local cluster of ``cfg.workers`` CPUs
    (default: one per core) and stops it at the end; any other address connects to that
    cluster, ships this ``ddouble`` package to its workers (its dependencies must be
    installed there) and leaves it running.  If Ray is already initialised in this process,
    that connection is used and left open.  Every trial ends as an entry: one that raises is
    retried once in its worker; one whose worker dies is rerun ``RAY_SYSTEM_RETRIES`` times
    by Ray and then reported as failed with Ray's error.  Trial files come back to the
    driver as bytes and are checked against their checksum before they are written.
    """
    try:
        import ray
        from ray.exceptions import RayError
    except ImportError as exc:
        raise ImportError("--ray needs the Ray extra: pip install 'ddouble[ray]'") from exc
    import ddouble

    out = Path(jobs[0][1])
    started = not ray.is_initialized()
    if started:
        options: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        if cfg.ray_address == "auto":
            # "local" always starts a new cluster (Ray's own "auto" only connects to one).
            options |= {"address": "local", "num_cpus": cfg.workers or mp.cpu_count()}
        else:
            package_dir = str(Path(ddouble.__file__).resolve().parent)
            # Remote workers get the driver's kernel pins and BLAS thread count
            # (ddouble.numerics): they may run on other CPUs.
            names = (*numerics.PINS, *numerics.BLAS_THREAD_VARS)
            pins = {k: os.environ[k] for k in names if os.environ.get(k)}
            options |= {
                "address": cfg.ray_address,
                "runtime_env": {"py_modules": [package_dir], "env_vars": pins},
            }
        try:
            ray.init(**options)
        except (ConnectionError, RuntimeError) as exc:
            raise ValueError(
                f"--ray {cfg.ray_address}: cannot start or reach the Ray cluster: {exc}"
            ) from exc
    remote = ray.remote(num_cpus=1, max_retries=RAY_SYSTEM_RETRIES)(_run_remote)
    pending = {remote.remote(spec): spec for spec, _ in jobs}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(ready[0])
            try:
                entry, data = ray.get(ready[0])
            except RayError as exc:
                yield _failed_entry(
                    spec, f"Ray: {type(exc).__name__}: {exc}", 1 + RAY_SYSTEM_RETRIES
                )
                continue
            yield _store_remote(out, entry, data)
    finally:
        for ref in pending:  # interrupted: do not leave trials running on a shared cluster
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _store_remote(out: Path, entry: dict[str, Any], data: bytes | None) -> dict[str, Any]:
    """Write a trial file that came back from a Ray worker into the dataset ``out``."""
    if entry["status"] != "ok":
        return entry
    if data is None or hashlib.sha256(data).hexdigest() != entry["sha256"]:
        return _failed_entry(
            entry["spec"], "the trial file came back from the Ray worker corrupt", 1
        )
    path = out / entry["file"]
    with written_whole(path) as tmp:
        tmp.write_bytes(data)
    return entry


def _write_manifest(
    path: Path, cfg: CollectConfig, specs: list[TrialSpec], entries: dict[str, Any], wall_s: float
) -> dict[str, Any]:
    ordered = [entries[s.trial_id] for s in specs if s.trial_id in entries]
    manifest = {
        "format_version": FORMAT_VERSION,
        "config": {
            "protocol": cfg.protocol,
            "trials": len(specs),
            "seed": cfg.seed,
            "real_backend": real_backend_of(specs[0].protocol) if specs else cfg.real_backend,
            **({"randomize_dynamics": True} if cfg.randomize_dynamics else {}),
        },
        "versions": _versions(),
        "collect_wall_s": wall_s,
        "complete": len(ordered) == len(specs) and all(e["status"] == "ok" for e in ordered),
        "failed": [e["trial_id"] for e in ordered if e["status"] != "ok"],
        "trials": ordered,
    }
    with written_whole(path) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1))
    return manifest
