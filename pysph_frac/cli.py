"""Command line: ``pysph-frac run|check|bench``.

Exit codes: 0 success, 1 failure (traceback only with ``--log-level DEBUG``),
2 bad input (scene, arguments, resume mismatch), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import math
import os
import sys
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from . import registry
from .health import HealthStop
from .params import ParameterError
from .simulation import DENSITY_MODELS, DIFFUSION_FORMS, resolve_threads

log = logging.getLogger("pysph_frac.cli")

EXIT_OK, EXIT_FAIL, EXIT_INPUT, EXIT_HEALTH, EXIT_INTERRUPT = 0, 1, 2, 3, 130
_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


class _InputError(Exception):
    """Bad input detected by the CLI itself (exit 2, message only)."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pysph-frac",
        description="Pairwise-force SPH (PF-SPH) for water in rock fractures.",
        epilog="Exit codes: 0 ok, 1 failure, 2 bad input, 130 interrupted.",
    )
    sub = p.add_subparsers(dest="command",
                           metavar="{run,check,sweep,calibrate,accuracy,bench}")
    sub.required = True

    r = sub.add_parser("run", help="run a scene (default: the built-in fracture scene)",
                       description="Validate a TOML scene, then run it, writing VTU frames, "
                                   "checkpoints, summary.json and run.log to the output folder.")
    r.add_argument("scene", nargs="?", metavar="SCENE.toml",
                   help="scene file (default: the built-in default scene)")
    r.add_argument("--out", metavar="DIR", help="output folder (default: [output] dir)")
    r.add_argument("--threads", type=int, metavar="N",
                   help="OpenMP threads, -1 = all (default: [run] threads)")
    r.add_argument("--t-end", type=float, metavar="S", dest="t_end",
                   help="simulated end time in s (overrides [run] t_end)")
    r.add_argument("--steps", type=int, metavar="N",
                   help="stop at this total step count (overrides [run] steps)")
    r.add_argument("--resume", action="store_true",
                   help="continue from the latest checkpoint in the output folder")
    r.add_argument("--force", action="store_true",
                   help="with --resume: accept a checkpoint whose scene differs; run a "
                        "scene beyond health.max_steps, or beyond --budget")
    r.add_argument("--budget", type=float, metavar="SECONDS",
                   help="wall-time budget [s]: probe the scene first (a few seconds), print the "
                        "settings (dx, N, c) of best expected accuracy that fit it, and refuse "
                        "to start a run predicted to overrun it (unless --force)")
    r.add_argument("--strict", action="store_true",
                   help="stop (exit 3) on every health condition, not only on non-finite "
                        "values and lost mass")
    r.add_argument("--overwrite", action="store_true",
                   help="start afresh even if the output folder holds checkpoints "
                        "(they are deleted)")
    r.add_argument("--log-level", default="INFO", type=str.upper, choices=_LEVELS,
                   metavar="LEVEL", help="DEBUG, INFO (default), WARNING or ERROR")

    c = sub.add_parser("check", help="validate a scene and print what it would run",
                       description="Validate a scene without running or writing anything.")
    c.add_argument("scene", nargs="?", metavar="SCENE.toml",
                   help="scene file (default: the built-in default scene)")
    c.add_argument("--no-estimate", action="store_true", dest="no_estimate",
                   help="skip the probe (a few seconds of steps, nothing written) that "
                        "estimates the wall time and each part's share of it")
    c.add_argument("--threads", type=int, metavar="N",
                   help="OpenMP threads of the estimate (default: [run] threads)")
    c.add_argument("--budget", type=float, metavar="SECONDS",
                   help="wall-time budget [s]: the settings (dx, N, c) of best expected "
                        "accuracy whose estimated wall time fits it, or what it buys "
                        "(pysph_frac.budget, docs/accuracy.md)")
    c.add_argument("--log-level", default="WARNING", type=str.upper, choices=_LEVELS,
                   metavar="LEVEL", help="DEBUG, INFO, WARNING (default) or ERROR")

    w = sub.add_parser("sweep", help="run a parameter sweep of a scene; tables 1 and 2",
                       description="Run every case (Cartesian product of [vary]) of a sweep "
                                   "file in its own folder, resuming interrupted cases and "
                                   "skipping finished ones (done.json), then write table1/2 "
                                   "(.csv, .md) and fits.json beside the paper's values.")
    w.add_argument("sweep", metavar="SWEEP.toml", help="sweep file (see pysph_frac.sweep)")
    w.add_argument("--out", metavar="DIR",
                   help="sweep folder (default: runs/<sweep name>)")
    w.add_argument("--threads", type=int, metavar="N",
                   help="OpenMP threads per case, -1 = all (default: the scene's; "
                        "with --jobs: cores // jobs)")
    w.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="cases run at the same time, each in its own process (default 1)")
    w.add_argument("--dry-run", action="store_true", dest="dry_run",
                   help="validate every case and list them with their status; run nothing")
    w.add_argument("--report-only", action="store_true", dest="report_only",
                   help="run nothing; assemble the tables from the finished cases")
    w.add_argument("--log-level", default="INFO", type=str.upper, choices=_LEVELS,
                   metavar="LEVEL", help="DEBUG, INFO (default), WARNING or ERROR")

    k = sub.add_parser("calibrate", help="calibrate s_ff and s_sf for a surface tension and "
                       "contact angle", description="Measure sigma on planar films and theta "
                       "on sessile drops and find the pairwise-force strengths s_ff, s_sf "
                       "(pysph_frac.calibration, docs/calibration.md). The full tier takes about "
                       "an hour on 2 cores at the paper's settings, --quick about 5 min; "
                       "both show the progress with an ETA on stderr.")
    k.add_argument("--sigma", type=float, default=0.0728, metavar="N/m",
                   help="target surface tension (default 0.0728)")
    k.add_argument("--theta", type=float, default=65.0, metavar="DEG",
                   help="target static contact angle (default 65)")
    k.add_argument("--dx", type=float, default=2e-4, metavar="M",
                   help="particle spacing (default 2e-4)")
    k.add_argument("--c", type=float, default=2.5, metavar="M/S",
                   help="artificial speed of sound (default 2.5)")
    k.add_argument("--n-neighbours", type=float, default=40.0, dest="n_neighbours",
                   metavar="N", help="h = N^(1/3) dx (default 40)")
    k.add_argument("--force", default="shigorina2019", metavar="MODEL",
                   help="registered pairwise-force shape whose strengths are calibrated "
                   "(default shigorina2019; 'smooth' is the liquid-like shape)")
    k.add_argument("--tension", choices=("none", "full", "bulk"), default=None,
                   help="EOS tension (default: 'full' for shigorina2019, the paper's model; "
                   "'none' for every other shape, the liquid settings; 'bulk' with "
                   "--density continuity, the reduced sweep's liquid)")
    k.add_argument("--density", choices=DENSITY_MODELS, default="summation",
                   help="density model of the films and drops (default summation, Eq 6; "
                   "'continuity' with its diffusion below, docs/liquid.md)")
    k.add_argument("--density-diffusion", type=float, default=0.1, dest="density_diffusion",
                   metavar="DELTA", help="with --density continuity: the diffusion's delta "
                   "(default 0.1)")
    k.add_argument("--diffusion-form", choices=DIFFUSION_FORMS, default="balanced",
                   dest="diffusion_form", help="with --density continuity: the diffusion's "
                   "form (default balanced)")
    k.add_argument("--ratios", type=str, default=None, metavar="Q1,Q2,...",
                   help="s_sf/s_ff of the sessile-drop sweep (default 0.7,0.8,0.9)")
    k.add_argument("--laplace", type=str, default="", metavar="R1,R2,...",
                   help="also check Laplace's law on free drops of these radii in dx")
    k.add_argument("--no-verify", action="store_true", dest="no_verify",
                   help="skip the verification run at the calibrated s_sf")
    k.add_argument("--anneal-dv", type=float, default=None, dest="anneal_dv", metavar="M/S",
                   help="rms velocity kick annealing the sessile drops (default 0.03 for "
                   "water at dx = 2e-4, scaled with sqrt(s_ff)/dx; 0: no annealing, "
                   "docs/calibration.md 4.7)")
    k.add_argument("--t-anneal", type=float, default=None, dest="t_anneal", metavar="S",
                   help="the kicks fall to zero at this time (default 0.25 s x dx/2e-4, "
                   "--quick 0.06 s x dx/2e-4)")
    k.add_argument("--quick", action="store_true",
                   help="the quick tier: 2 seeds per film, shorter runs, about 5 min on 2 "
                   "cores at the paper's settings; its uncertainties include the measured "
                   "quick-vs-full difference (docs/calibration.md 5)")
    k.add_argument("--threads", type=int, default=None, metavar="N",
                   help="OpenMP threads (default: OMP_NUM_THREADS or all)")
    k.add_argument("--out", metavar="FILE.json", help="write the result as JSON")
    k.add_argument("--log-level", default="WARNING", type=str.upper, choices=_LEVELS,
                   metavar="LEVEL", help="DEBUG, INFO, WARNING (default) or ERROR")

    a = sub.add_parser("accuracy", help="what accuracy costs: benchmarks with known answers "
                       "at varied resolution, N, c, kernel and time step",
                       description="Run the error-against-cost study (pysph_frac.accuracy, "
                       "docs/accuracy.md): shear-wave decay, Poiseuille flux between walls "
                       "and a hydrostatic column, each at its base settings and with one "
                       "knob changed at a time; writes results.csv, results.md, fits.json "
                       "and two figures. Resumable: rerun the same command.")
    a.add_argument("--quick", action="store_true",
                   help="the quick tier (a few minutes on 2 cores; default: the full tier)")
    a.add_argument("--out", metavar="DIR", default=None,
                   help="study folder (default: runs/accuracy_quick or runs/accuracy)")
    a.add_argument("--threads", type=int, default=None, metavar="N",
                   help="OpenMP threads per case (default: OMP_NUM_THREADS or all)")
    a.add_argument("--log-level", default="WARNING", type=str.upper, choices=_LEVELS,
                   metavar="LEVEL", help="of the runs: DEBUG, INFO, WARNING (default) or ERROR")

    sub.add_parser("bench", help="benchmarks (pysph_frac.bench); arguments are passed on",
                   add_help=False)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pysph-frac``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        try:
            if argv and argv[0] == "bench":
                return _bench(argv[1:])
            args = _parser().parse_args(argv)
        except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
            if exc.code is None:
                return EXIT_OK
            return int(exc.code) if isinstance(exc.code, int) else EXIT_INPUT
        if args.command == "check":
            return _check(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "calibrate":
            return _calibrate(args)
        if args.command == "accuracy":
            return _accuracy(args)
        return _run(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPT


# -- accuracy -----------------------------------------------------------------------------------
def _accuracy(args: argparse.Namespace) -> int:
    from .accuracy import run_study

    tier = "quick" if args.quick else "full"
    out = Path(args.out) if args.out else Path("runs") / (
        "accuracy_quick" if args.quick else "accuracy")
    try:
        threads = resolve_threads(args.threads)
    except ParameterError as exc:
        _err(str(exc))
        return EXIT_INPUT
    with _logging(args.log_level):
        print(f"accuracy study ({tier} tier) in {out}, {threads} thread(s) per case")
        run_study(out, tier, threads, progress=print)
    print(f"results: {out / 'results.md'}")
    return EXIT_OK


# -- helpers ------------------------------------------------------------------------------------
def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _load(scene_arg: str | None) -> Any:
    from .scene import load_default_scene, load_scene

    return load_default_scene() if scene_arg is None else load_scene(scene_arg)


@contextlib.contextmanager
def _logging(level: str, log_file: Path | None = None) -> Iterator[None]:
    """A stderr handler (and run.log) on the "pysph_frac" logger, removed afterwards."""
    logger = logging.getLogger("pysph_frac")
    old_level = logger.level
    handlers: list[logging.Handler] = []
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    handlers.append(sh)
    if log_file is not None:
        fh = logging.FileHandler(log_file, encoding="utf-8")
        fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        handlers.append(fh)
    logger.setLevel(getattr(logging, level))
    for h in handlers:
        logger.addHandler(h)
    try:
        yield
    finally:
        for h in handlers:
            logger.removeHandler(h)
            h.close()
        logger.setLevel(old_level)


@contextlib.contextmanager
def _tqdm_safe_logging() -> Iterator[None]:
    """Keep log lines from breaking a tqdm bar (only when stderr is a terminal)."""
    try:
        from tqdm.contrib.logging import logging_redirect_tqdm
    except ImportError:
        yield
        return
    if sys.stderr.isatty():
        with logging_redirect_tqdm(loggers=[logging.getLogger("pysph_frac")]):
            yield
    else:
        yield


def _fmt_t(x: float | None) -> str:
    return "unset" if x is None else f"{x:.6g} s"


# -- check ------------------------------------------------------------------------------------
def _check(args: argparse.Namespace) -> int:
    from .scene import SceneError

    try:
        _check_budget(args.budget)
        if args.budget is not None and args.no_estimate:
            raise _InputError("--budget: needs the estimate's probe; leave out --no-estimate")
    except _InputError as exc:
        _err(str(exc))
        return EXIT_INPUT
    with _logging(args.log_level):
        try:
            scene = _load(args.scene)
            sim = scene.make_simulation()
            sim.attach()
        except (SceneError, ParameterError) as exc:
            _err(str(exc))
            return EXIT_INPUT
        except Exception as exc:
            _err(f"error: {type(exc).__name__}: {exc}")
            if args.log_level == "DEBUG":
                traceback.print_exc()
            return EXIT_FAIL
        dx, h = scene.dx, scene.h
        print(f"scene {scene.name!r} ({scene.source}): OK")
        blocks = ", ".join(f"{p} {s} {n}" for p, s, n in scene.block_counts())
        print(f"  particles: {scene.n_fluid} fluid, {scene.n_solid} solid ({blocks})")
        print(f"  dx = {dx:.6g} m, h = {h:.6g} m (h/dx = {h / dx:.4g}, "
              f"~{4 / 3 * math.pi * (h / dx) ** 3:.0f} neighbours in the support)")
        d = sim.domain
        print(f"  domain: lo {d.lo.tolist()} m, hi {d.hi.tolist()} m, periodic "
              f"{[bool(p) for p in d.periodic]}")
        for line in scene.stability_lines():
            print(f"  {line}")
        for k, v in sim.components().items():
            print(f"  {k}: {v}")
        for e in sim.effects():
            print(f"  effect: {e}")
        dt = sim.dt
        lims = getattr(sim.integrator, "limits", None)
        extra = ""
        if callable(lims):
            extra = " (" + ", ".join(f"{k} {v:.3g} s" for k, v in lims(sim).items()) + ")"
        print(f"  dt at t = 0: {dt:.4g} s{extra}")
        t_end, steps = scene.t_end, scene.steps
        n_est = [x for x in (steps, None if t_end is None else math.ceil(t_end / dt))
                 if x is not None]
        print(f"  t_end = {_fmt_t(t_end)}, steps = {steps if steps else 'unset'}: about "
              f"{min(n_est)} steps at that dt")
        print(f"  output: {scene.out_dir}")
        limit = scene.config["health"]["max_steps"]
        if min(n_est) > limit:
            _err(f"{scene.source}: run.t_end / run.steps: about {min(n_est):.3g} steps, "
                 f"beyond health.max_steps = {limit:g}; `run` refuses it unless --force")
            return EXIT_INPUT
        est = None
        if not args.no_estimate:
            from .estimate import probe

            try:
                threads = None if args.threads is None else resolve_threads(args.threads)
            except ParameterError as exc:
                _err(str(exc))
                return EXIT_INPUT
            est = probe(scene, threads)
            for line in est.lines():
                print(f"  {line}")
        from .accuracy.expected import expected_lines

        for line in expected_lines(scene, est):
            print(f"  {line}")
        if args.budget is not None:
            from .budget import suggest

            for line in suggest(scene, est, args.budget,
                                lambda sc: probe(sc, est.threads))[1]:
                print(f"  {line}")
    return EXIT_OK


def _check_budget(budget: float | None) -> None:
    if budget is not None and not (budget > 0 and math.isfinite(budget)):
        raise _InputError(f"--budget: must be a wall time > 0 s, got {budget}")


# -- run ----------------------------------------------------------------------------------------
def _run(args: argparse.Namespace) -> int:
    from .io.checkpoint import latest_checkpoint, load_checkpoint
    from .scene import SceneError, scene_differences

    debug = args.log_level == "DEBUG"
    # 1. validate everything before anything is written
    try:
        scene = _load(args.scene)
        overrides: dict[str, Any] = {}
        if args.t_end is not None:
            overrides["run.t_end"] = args.t_end
        if args.steps is not None:
            overrides["run.steps"] = args.steps
        if args.threads is not None:
            overrides["run.threads"] = args.threads
        if args.out is not None:
            overrides["output.dir"] = args.out
        if overrides:
            scene = scene.with_overrides(overrides)
        n_steps = scene.estimated_steps()
        limit = scene.config["health"]["max_steps"]
        if n_steps is not None and n_steps > limit and not args.force:
            raise _InputError(
                f"{scene.source}: run.t_end / run.steps: the run would take about "
                f"{n_steps:.3g} steps (at least), beyond health.max_steps = {limit:g}; "
                "shorten run.t_end, set run.steps, raise health.max_steps, or use --force")
        out = scene.out_dir
        text = scene.resolved_toml()
        state = None
        ck = latest_checkpoint(out)
        if args.resume:
            if ck is None:
                print(f"no checkpoint in {out}: starting a fresh run", file=sys.stderr)
            else:
                state = load_checkpoint(ck)
                diff = scene_differences(state["scene_toml"], text)
                if diff and not args.force:
                    raise _InputError(
                        f"cannot resume from {ck}: its scene differs from the current one in\n  "
                        + "\n  ".join(diff)
                        + "\n(use --force to resume anyway)")
                if diff:
                    print(f"warning: resuming from {ck} although its scene differs in "
                          f"{len(diff)} key(s) (--force); output schedules restart by "
                          "position", file=sys.stderr)
        elif ck is not None and not args.overwrite:
            raise _InputError(
                f"{out} already holds checkpoints of an earlier run (latest: {ck.name}); use "
                "--resume to continue it, --overwrite to start over, or --out elsewhere")
        _check_budget(args.budget)
        args.budget_lines = _budget_gate(args, scene) if args.budget is not None else []
    except (SceneError, ParameterError, _InputError) as exc:
        _err(str(exc))
        return EXIT_INPUT
    except (OSError, ValueError) as exc:
        _err(f"error: {exc}")
        return EXIT_INPUT

    # 2. set up the output folder (locked: one live run per folder) and logging, build, run
    from .io.lock import FolderLocked, RunLock, remove_stale_temporaries

    lock = RunLock(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK | os.X_OK):
            raise PermissionError(f"not writable: {out}")
        lock.acquire()
    except FolderLocked as exc:
        _err(f"error: output.dir (or --out): {exc}")
        return EXIT_INPUT
    except OSError as exc:
        # a folder that cannot be made or written is bad input, found before anything ran
        _err(f"error: output.dir (or --out): cannot create or write the output folder "
             f"{out}: {exc}")
        return EXIT_INPUT
    try:
        if args.overwrite and state is None:
            for old in out.glob("checkpoint_*.h5"):
                old.unlink()
        remove_stale_temporaries(out)
        return _run_locked(args, scene, out, text, state, ck, debug)
    finally:
        lock.release()


def _budget_gate(args: argparse.Namespace, scene: Any) -> list[str]:
    """`run --budget`: probe the scene, print what the budget buys, and refuse a run
    predicted to overrun it (unless --force).  The lines, to be logged in run.log."""
    from .budget import suggest
    from .estimate import probe

    threads = scene.config["run"]["threads"] if args.threads is None else args.threads
    est = probe(scene, resolve_threads(threads))
    best, lines = suggest(scene, est, args.budget, lambda sc: probe(sc, est.threads))
    if args.resume:
        lines.insert(1, "  (the estimate is of the whole run from t = 0, not of what is left "
                        "after the checkpoint)")
    for line in lines:
        print(line, flush=True)
    if est.wall_s > args.budget and not args.force:
        raise _InputError(
            f"--budget: the run is estimated to take {est.wall_s:.0f} s, beyond the budget "
            f"of {args.budget:g} s; "
            + ("change the scene (the best setting that fits is above), " if best else "")
            + "raise --budget, or use --force")
    return lines


def _run_locked(args: argparse.Namespace, scene: Any, out: Path, text: str,
                state: dict[str, Any] | None, ck: Path | None, debug: bool) -> int:
    from .io.checkpoint import latest_checkpoint
    from .scene import SceneError

    sim = None
    with _logging(args.log_level, out / "run.log"):
        try:
            log.info("scene %r from %s: %d fluid + %d solid particles, dx = %g m, h = %g m",
                     scene.name, scene.source, scene.n_fluid, scene.n_solid, scene.dx, scene.h)
            log.debug("resolved scene:\n%s", text)
            for line in getattr(args, "budget_lines", []):
                log.info("%s", line)
            sim, _ = scene.build()
            if args.strict:
                sim.health.strict()
            if state is not None:
                sim.set_state(state)
                log.info("resumed from %s at step %d, t = %.6g s", ck, sim.step, sim.time)
            kw = scene.run_kwargs(sim)
            if kw["n_steps"] == 0 or (kw["t_end"] is not None
                                      and sim.time >= kw["t_end"] * (1 - 1e-12)):
                log.info("nothing to do: the run is already complete (step %d, t = %.6g s)",
                         sim.step, sim.time)
            else:
                log.info("output: %s", out)
                with _tqdm_safe_logging():
                    sim.run(**kw)
        except KeyboardInterrupt:
            if sim is not None and sim.step > 0:
                _err(f"interrupted at step {sim.step}, t = {sim.time:.6g} s; final checkpoint "
                     f"in {out} (continue with --resume)")
            else:
                _err("interrupted before the first step")
            return EXIT_INTERRUPT
        except (SceneError, ParameterError) as exc:
            _err(str(exc))
            return EXIT_INPUT
        except HealthStop as exc:
            good = latest_checkpoint(out)
            _err(f"stopped: {exc}\n" + (f"last good checkpoint: {good}" if good is not None
                                         else "no checkpoint was written before the stop"))
            return EXIT_HEALTH
        except Exception as exc:
            log.error("%s: %s", type(exc).__name__, exc)
            if debug:
                traceback.print_exc()
            return EXIT_FAIL
    print(f"output: {out}")
    print(f"summary: {out / 'summary.json'}")
    return EXIT_OK


# -- sweep ------------------------------------------------------------------------------------
def _sweep(args: argparse.Namespace) -> int:
    from .scene import SceneError
    from .sweep import SweepError, load_sweep, run_sweep

    if args.dry_run and args.report_only:
        _err("--dry-run and --report-only exclude each other")
        return EXIT_INPUT
    if args.threads is not None and (args.threads == 0 or args.threads < -1):
        _err(f"--threads: must be -1 (all cores) or >= 1, got {args.threads}")
        return EXIT_INPUT
    if args.jobs < 1:
        _err(f"--jobs: must be >= 1, got {args.jobs}")
        return EXIT_INPUT
    with _logging(args.log_level):
        try:
            sw = load_sweep(args.sweep)
        except SweepError as exc:
            _err(str(exc))
            return EXIT_INPUT
        out = Path(args.out) if args.out else Path("runs") / sw.name
        try:
            with _tqdm_safe_logging():
                status = run_sweep(sw, out, args.threads, dry_run=args.dry_run,
                                   report_only=args.report_only, echo=print, jobs=args.jobs)
        except KeyboardInterrupt:
            _err(f"interrupted; finished cases keep their done.json, the running one its "
                 f"checkpoints: rerun `pysph-frac sweep {args.sweep}` to continue")
            return EXIT_INTERRUPT
        except (SweepError, SceneError, ParameterError) as exc:
            _err(str(exc))
            return EXIT_INPUT
        except Exception as exc:
            log.error("%s: %s", type(exc).__name__, exc)
            if args.log_level == "DEBUG":
                traceback.print_exc()
            return EXIT_FAIL
    failed = [k for k, v in status.items() if v == "failed"]
    if not args.dry_run:
        print(f"sweep folder: {out}")
        if (out / "table1.md").exists():
            print(f"tables: {out / 'table1.md'}, {out / 'table2.md'}")
    if failed:
        _err(f"{len(failed)} case(s) failed: {', '.join(failed)} (see their run.log)")
        return EXIT_FAIL
    return EXIT_OK


# -- bench ------------------------------------------------------------------------------------
def _bench(argv: list[str]) -> int:
    try:
        mod = importlib.import_module("pysph_frac.bench")
    except ModuleNotFoundError as exc:
        if exc.name not in ("pysph_frac.bench",):
            raise
        _err("pysph-frac bench: not available (pysph_frac.bench is not installed)")
        return EXIT_FAIL
    rc = mod.main(argv)
    return int(rc) if rc is not None else EXIT_OK


# -- calibrate ------------------------------------------------------------------------------------
def _calibrate(args: argparse.Namespace) -> int:
    from . import calibration as cal

    def floats(text: str | None, name: str) -> list[float]:
        if not text:
            return []
        try:
            return [float(t) for t in text.split(",") if t.strip()]
        except ValueError:
            raise _InputError(
                f"--{name}: expected comma-separated numbers, got {text!r}") from None

    try:
        ratios = floats(args.ratios, "ratios") if args.ratios else [0.7, 0.8, 0.9]
        radii = floats(args.laplace, "laplace")
        for name, v in (("sigma", args.sigma), ("dx", args.dx), ("c", args.c),
                        ("n-neighbours", args.n_neighbours)):
            if not (v > 0 and math.isfinite(v)):
                raise _InputError(f"--{name}: must be > 0, got {v}")
        if not (args.density_diffusion >= 0 and math.isfinite(args.density_diffusion)):
            raise _InputError(f"--density-diffusion: must be >= 0, got {args.density_diffusion}")
        if not 0.0 < args.theta < 180.0:
            raise _InputError(f"--theta: must be in (0, 180) deg, got {args.theta}")
        if args.force not in registry.names("force"):
            raise _InputError(f"--force: unknown force {args.force!r}; registered: "
                              f"{', '.join(registry.names('force'))}")
        if args.threads is not None and args.threads < 1 and args.threads != -1:
            raise _InputError(f"--threads: must be >= 1 or -1, got {args.threads}")
        if args.anneal_dv is not None and not (args.anneal_dv >= 0
                                               and math.isfinite(args.anneal_dv)):
            raise _InputError(f"--anneal-dv: must be >= 0 m/s, got {args.anneal_dv}")
        tier = "quick" if args.quick else "full"
        t_settle = cal.tier_protocol(tier, cal.Resolution(dx=args.dx))["contact_kw"].get(
            "t_settle", cal.protocol_time(cal.T_SETTLE, cal.Resolution(dx=args.dx)))
        if args.t_anneal is not None and not 0.0 < args.t_anneal < t_settle:
            raise _InputError(f"--t-anneal: must be in (0, {t_settle}) s (the settling "
                              f"time), got {args.t_anneal}")
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    except _InputError as exc:
        _err(str(exc))
        return EXIT_INPUT
    except OSError as exc:
        _err(f"error: cannot write {args.out}: {exc}")
        return EXIT_INPUT
    tension = args.tension or ("full" if args.force == "shigorina2019" else "none")
    res = cal.Resolution(dx=args.dx, n_neighbours=args.n_neighbours, c=args.c,
                         threads=args.threads, force_model=args.force, tension=tension,
                         density=args.density, density_diffusion=args.density_diffusion,
                         density_diffusion_form=args.diffusion_form)
    contact: dict[str, Any] = {}
    if args.anneal_dv is not None:
        contact["anneal_dv"] = args.anneal_dv
    if args.t_anneal is not None:
        contact["t_anneal"] = args.t_anneal
    # a bar with the ETA on a terminal (tqdm), else a line every 20 s on stderr
    tracker = cal.CalibrationProgress(stream=sys.stderr)
    with _logging(args.log_level), _tqdm_safe_logging():
        try:
            out = cal.calibrate(args.sigma, args.theta, res, ratios=ratios,
                                laplace_radii=radii, verify=not args.no_verify,
                                progress=tracker.write, tier=tier, tracker=tracker,
                                contact_kw=contact)
        except Exception as exc:
            log.error("%s: %s", type(exc).__name__, exc)
            if args.log_level == "DEBUG":
                traceback.print_exc()
            return EXIT_FAIL
        finally:
            tracker.close()
    print(out.summary())
    if args.out:
        from .io.atomic import atomic_write

        with atomic_write(args.out) as f:
            f.write(out.to_json() + "\n")
        print(f"result: {args.out}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
