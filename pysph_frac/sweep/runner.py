"""Running a sweep: each case resumable in its own folder, serially or in processes."""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..analysis.front import (
    FRONT_CSV,
)
from ..io.atomic import write_json_atomic
from .spec import (
    DONE,
    MANIFEST,
    Case,
    Sweep,
    SweepError,
    sweep_from_dict,
)
from .tables import _json_clean, assemble_tables, case_front

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

log = logging.getLogger(__name__)


# -- running ------------------------------------------------------------------------------------
Runner = Callable[[Case, Path, "int | None"], None]
Validator = Callable[[Case], None]


def scene_validator(case: Case) -> None:
    """Load the base scene with the case's overrides; raises SceneError if invalid."""
    from ..scene import load_scene

    load_scene(case.base).with_overrides(case.overrides)


def scene_runner(case: Case, out_dir: Path, threads: int | None = None) -> None:
    """Run one case as ``pysph-frac run --resume --out out_dir`` would.

    Continues from the latest checkpoint in `out_dir` if there is one (refusing a checkpoint
    of a different scene), builds the scene's reporters (checkpoints, VTU frames, summary,
    the front tracker of an ``[analysis]`` section) into `out_dir` and runs to the scene's
    end. Log lines of the run (at the level of the "pysph_frac" logger) also go to
    ``out_dir/run.log``.

    Parameters
    ----------
    case : Case
    out_dir : Path
        The case folder.
    threads : int, optional
        OpenMP threads (default: the scene's ``run.threads``).
    """
    from ..io.lock import FolderLocked, RunLock, remove_stale_temporaries
    from ..scene import load_scene

    scene = load_scene(case.base).with_overrides({**case.overrides, "output.dir": str(out_dir)})
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with RunLock(out_dir):
            remove_stale_temporaries(out_dir)
            _run_case_locked(case, scene, out_dir, threads)
    except FolderLocked as exc:
        raise SweepError(case.name, [str(exc)]) from None


def _run_case_locked(case: Case, scene: Any, out_dir: Path, threads: int | None) -> None:
    from ..io.checkpoint import latest_checkpoint, load_checkpoint
    from ..scene import scene_differences

    state = None
    ck = latest_checkpoint(out_dir)
    if ck is not None:
        state = load_checkpoint(ck)
        diff = scene_differences(state["scene_toml"], scene.resolved_toml())
        if diff:
            raise SweepError(case.name, [f"cannot resume from {ck}: its scene differs in "
                                         + "; ".join(diff) + " (delete the case folder to "
                                         "start it over)"])
    logger = logging.getLogger("pysph_frac")
    fh = logging.FileHandler(out_dir / "run.log", encoding="utf-8")
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger.addHandler(fh)
    try:
        sim, _ = scene.build(out_dir=out_dir, threads=threads)
        if state is not None:
            sim.set_state(state)
            log.info("case %s: resumed from %s at step %d, t = %.6g s", case.name, ck.name,
                     sim.step, sim.time)
        kw = scene.run_kwargs(sim)
        if kw["n_steps"] == 0 or (kw["t_end"] is not None
                                  and sim.time >= kw["t_end"] * (1 - 1e-12)):
            log.info("case %s: already complete (t = %.6g s)", case.name, sim.time)
        else:
            sim.run(**kw)
    finally:
        logger.removeHandler(fh)
        fh.close()


def _write_manifest(sw: Sweep, out: Path, cases: Sequence[Case]) -> None:
    write_json_atomic(out / MANIFEST, _json_clean({
        "sweep": sw.source, "name": sw.name, "base": str(sw.base),
        # a list of [key, values] pairs: the key order makes the case names (JSON objects
        # are written with sorted keys)
        "vary": [[k, v] for k, v in sw.vary.items()], "row_key": sw.row_key,
        "column_keys": sw.column_keys,
        "analysis": sw.analysis, "table": sw.table,
        "cases": [{"name": c.name, "values": c.values, "labels": c.labels,
                   "overrides": c.overrides} for c in cases],
    }))


def load_manifest(out: str | os.PathLike[str]) -> Sweep:
    """The Sweep of a sweep folder, rebuilt from its ``sweep.json`` (presets left out).

    Enough to name the cases and assemble the tables (``--report-only`` without the sweep
    file); the cases' overrides are in the manifest's ``cases`` list.
    """
    p = Path(out) / MANIFEST
    m = json.loads(p.read_text(encoding="utf-8"))
    raw: dict[str, Any] = {"base": m["base"], "name": m["name"],
                           "vary": dict(m["vary"]) if isinstance(m["vary"], list)
                           else m["vary"]}
    for k in ("analysis", "table"):
        if m.get(k):
            raw[k] = {kk: vv for kk, vv in m[k].items() if vv is not None}
    return sweep_from_dict(raw, source=str(p))


def done_case_change(case: Case, d: Path) -> tuple[str, list[str]]:
    """How a done case in folder ``d`` differs from what the sweep asks of it now.

    Returns ``("same", [])``, ``("extend", [old t_end -> new t_end])`` when only
    ``run.t_end`` grew (the case can be resumed), or ``("changed", differences)``. The
    settings compared are the case's resolved scene (``scene_resolved.toml``, written by
    the scene runner) against the base scene with the case's overrides, or, for a runner
    that writes no scene, the overrides stored in ``done.json``.
    """
    from ..scene import RESOLVED_NAME, load_scene, scene_differences

    stored = d / RESOLVED_NAME
    diffs: list[str]
    if stored.exists():
        old_toml = stored.read_text(encoding="utf-8")
        cur = load_scene(case.base).with_overrides(
            {**case.overrides, "output.dir": str(d)})
        diffs = scene_differences(old_toml, cur.resolved_toml())
        t_old = tomllib.loads(old_toml).get("run", {}).get("t_end")
        t_new = cur.config.get("run", {}).get("t_end")
    else:
        info = json.loads((d / DONE).read_text(encoding="utf-8"))
        old = info.get("overrides") or {}
        new = _json_clean(dict(case.overrides))
        diffs = [f"{k}: {json.dumps(old.get(k, '(unset)'))} -> "
                 f"{json.dumps(new.get(k, '(unset)'))}"
                 for k in sorted(set(old) | set(new))
                 if k != "run.t_end" and old.get(k, "(unset)") != new.get(k, "(unset)")]
        t_old, t_new = old.get("run.t_end"), new.get("run.t_end")
    if diffs:
        return "changed", diffs
    if t_old == t_new or t_old is None or t_new is None:
        return "same", []
    if t_new > t_old:
        return "extend", [f"run.t_end: {t_old} -> {t_new} s"]
    return "changed", [f"run.t_end: {t_old} -> {t_new} s (the case ran longer than now asked)"]


def case_status(out: Path, case: Case) -> str:
    """``"done"`` (done.json), ``"partial"`` (checkpoint, no done.json) or ``"new"``."""
    d = out / case.name
    if (d / DONE).exists():
        return "done"
    if any(d.glob("checkpoint_*.h5")):
        return "partial"
    return "new"


def _timed_run(runner: Runner, case: Case, d: Path, threads: int | None,
               log_level: int | None = None) -> float:
    """Run one case; its wall time [s] (module level, so a process pool can pickle it).

    ``log_level``: level of the "pysph_frac" logger in a worker process, so that its
    run.log gets the lines the serial sweep would write."""
    if log_level is not None:
        logging.getLogger("pysph_frac").setLevel(log_level)
    t0 = time.perf_counter()
    runner(case, d, threads)
    return time.perf_counter() - t0


#: set by the parent of a --jobs pool when the sweep is stopped (in a worker process)
_STOP: Any = None


def _worker_init(stop: Any) -> None:
    """Set up a --jobs worker.  It ignores the terminal's Ctrl-C: the parent stops the
    pool instead (``stop`` set, then one SIGTERM per worker), so a case ends at a step
    boundary with its checkpoint; a second interrupt of the parent sends a second
    SIGTERM, which cuts the step short, as a second Ctrl-C does in a single run."""
    global _STOP
    _STOP = stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_run(runner: Runner, case: Case, d: Path, threads: int | None,
              log_level: int | None) -> float:
    """:func:`_timed_run` in a worker; a case taken after the sweep was stopped is not
    started (the pool may have handed it over already)."""
    if _STOP is not None and _STOP.is_set():
        raise KeyboardInterrupt("the sweep was stopped before this case started")
    return _timed_run(runner, case, d, threads, log_level)


def _signal_workers(sig: int) -> None:
    import multiprocessing as mp

    for p in mp.active_children():
        try:
            os.kill(p.pid, sig)  # type: ignore[arg-type]
        except ProcessLookupError:
            pass


def _sigterm_as_interrupt() -> Any:
    """In the main thread, over the default handler: SIGTERM raises KeyboardInterrupt,
    so that a sweep stopped by ``kill`` or a batch system stops its workers too (by
    default the parent dies at once and the workers run on through the queue).
    Returns the handler to restore, or None."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    return signal.signal(signal.SIGTERM, handler)


def run_sweep(sw: Sweep, out: str | os.PathLike[str], threads: int | None = None, *,
              dry_run: bool = False, report_only: bool = False, runner: Runner | None = None,
              validate: Validator | None = None,
              echo: Callable[[str], None] | None = None, jobs: int = 1) -> dict[str, str]:
    """Run every case of a sweep that is not done yet, then assemble the tables.

    Parameters
    ----------
    sw : Sweep
    out : path
        The sweep folder; case ``c`` runs in ``out/c.name``.
    threads : int, optional
        OpenMP threads per case.
    dry_run : bool
        Validate every case and print the plan (name, status, overrides); write nothing.
    report_only : bool
        Run nothing; assemble the tables from the cases that are done.
    runner : callable, optional
        ``runner(case, case_dir, threads)``; default :func:`scene_runner`. It must leave the
        case complete when it returns (an exception marks the case failed).
    validate : callable, optional
        ``validate(case)``, raising on an invalid case; default :func:`scene_validator`.
        All cases are validated before the first one runs.
    echo : callable, optional
        Receives one line per case (default: the module logger at INFO).
    jobs : int
        Cases run at the same time, each in its own process (default 1: one after the
        other, in this process).  With ``jobs > 1`` the runner must be picklable (the
        default is), and ``threads`` defaults to cores // jobs.  Two 1-thread cases use
        a 2-core machine better than one 2-thread case: the per-step NumPy work and the
        list builds are serial.

    Returns
    -------
    dict
        Case name -> ``"done"`` (skipped), ``"ran"``, ``"failed"``, or in a dry run / report
        the current status (``"done"``, ``"partial"``, ``"new"``; in a dry run also
        ``"extend"`` or ``"changed"``, see :func:`done_case_change`).

    Raises
    ------
    SweepError
        If a case is invalid, or a done case's settings changed (other than a longer
        ``run.t_end``); nothing runs then.

    Notes
    -----
    A finished case gets ``done.json`` (written atomically) with its values, overrides,
    simulated end time and front statistics (:func:`case_front`).
    """
    out = Path(out)
    runner = scene_runner if runner is None else runner
    validate = scene_validator if validate is None else validate
    say = echo if echo is not None else log.info
    cases = sw.cases
    status: dict[str, str] = {}
    if report_only:
        for c in cases:
            status[c.name] = case_status(out, c)
        if out.exists():
            _write_manifest(sw, out, cases)
            assemble_tables(sw, out)
        return status
    errs = []
    for c in cases:
        try:
            validate(c)
        except Exception as exc:  # SceneError, ParameterError, OSError: all reported at once
            errs.append(f"case {c.name}: {exc}")
    if errs:
        raise SweepError(sw.source, errs)
    changes = {c.name: done_case_change(c, out / c.name) for c in cases
               if (out / c.name / DONE).exists()}
    if dry_run:
        for i, c in enumerate(cases, 1):
            st, note = case_status(out, c), ""
            kind, what = changes.get(c.name, ("same", []))
            if kind != "same":
                st, note = kind, f" ({'; '.join(what)})"
            status[c.name] = st
            over = ", ".join(f"{k} = {v!r}" for k, v in c.overrides.items())
            say(f"[{i}/{len(cases)}] {c.name}: {st}{note}; {over}")
        say(f"{len(cases)} case(s) in {out} (dry run: nothing run or written)")
        return status
    if jobs < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    errs = [f"case {n}: finished with other settings ({'; '.join(d)}); delete its folder "
            f"{out / n} to run it again, or use another --out"
            for n, (kind, d) in changes.items() if kind == "changed"]
    if errs:
        raise SweepError(sw.source, errs)
    out.mkdir(parents=True, exist_ok=True)
    _write_manifest(sw, out, cases)
    todo = []
    for i, c in enumerate(cases, 1):
        kind, what = changes.get(c.name, ("new", []))
        if kind == "same":
            status[c.name] = "done"
            say(f"[{i}/{len(cases)}] {c.name}: done, skipped")
        else:
            if kind == "extend":
                say(f"[{i}/{len(cases)}] {c.name}: done, to be extended ({what[0]})")
            todo.append((i, c))

    def start(i: int, c: Case, verb: str = "running") -> Path:
        say(f"[{i}/{len(cases)}] {c.name}: {verb}"
            + (" (resuming)" if case_status(out, c) == "partial" else ""))
        d = out / c.name
        d.mkdir(parents=True, exist_ok=True)
        return d

    def finish(i: int, c: Case, d: Path, wall: float | BaseException) -> None:
        if isinstance(wall, BaseException):
            log.error("case %s failed: %s: %s", c.name, type(wall).__name__, wall)
            status[c.name] = "failed"
            return
        front = case_front(sw, d)
        if front is None:
            log.warning("case %s: no %s (does the base scene have an [analysis] section?)",
                        c.name, FRONT_CSV)
        write_json_atomic(d / DONE, _json_clean({
            "case": c.name, "values": c.values, "labels": c.labels, "overrides": c.overrides,
            "front": front, "wall_time_s": wall, "threads": threads, "jobs": jobs,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }))
        status[c.name] = "ran"
        if front is not None:
            say(f"[{i}/{len(cases)}] {c.name}: v_mean = {front['v_mean']:.4g} m/s, "
                f"sigma_v = {front['v_std']:.3g} m/s ({front['n']} sections), "
                f"{wall:.0f} s")

    def outcome(fn: Callable[[], float]) -> float | BaseException:
        """fn()'s wall time, or the exception that failed the case."""
        try:
            return fn()
        except KeyboardInterrupt:
            raise
        except Exception as exc:
            return exc

    if jobs == 1 or len(todo) <= 1:
        for i, c in todo:
            d = start(i, c)
            finish(i, c, d, outcome(lambda c=c, d=d: _timed_run(runner, c, d, threads)))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        if threads is None:
            threads = max(1, (os.cpu_count() or 1) // jobs)
        level = logging.getLogger("pysph_frac").getEffectiveLevel()
        # spawn, not fork: a forked OpenMP runtime can hang in the child
        ctx = mp.get_context("spawn")
        stop = ctx.Event()
        ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                 initargs=(stop,))
        old_term = _sigterm_as_interrupt()
        try:
            futs = {ex.submit(_pool_run, runner, c, d, threads, level): (i, c, d)
                    for i, c in todo for d in [start(i, c, f"queued ({jobs} at a time)")]}
            # each case is marked done as soon as it ends, not after the cases queued
            # before it: a sweep stopped meanwhile keeps it
            for f in as_completed(futs):
                i, c, d = futs[f]
                finish(i, c, d, outcome(f.result))
        except KeyboardInterrupt:
            # Ctrl-C or SIGTERM: no case starts any more, each running one ends its step,
            # checkpoints and stops; a second interrupt cuts the running steps short
            stop.set()
            ex.shutdown(wait=False, cancel_futures=True)
            _signal_workers(signal.SIGTERM)
            try:
                ex.shutdown(wait=True)
            except KeyboardInterrupt:
                _signal_workers(signal.SIGTERM)
                ex.shutdown(wait=True)
            raise
        finally:
            ex.shutdown(wait=True)
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
    assemble_tables(sw, out)
    return status
