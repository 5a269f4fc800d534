r"""Parameter sweeps over fracture scenes, and the paper's Tables 1 and 2 from their results.

A *sweep file* (TOML) names a base scene and the values to vary; every combination
(Cartesian product, first key outermost) is one *case*, run in its own folder::

    base = "reduced_fracture.toml"          # relative to the sweep file
    name = "roughness_study"                # optional; default: the file's stem

    [vary]
    "injection.Q" = [4e-6, 2e-5, 1e-4, 5e-4]
    "fracture.roughness" = ["smooth", "D10"]

    [overrides]                             # optional: set in every case
    "output.vtu_every" = 0.05

    [roughness.D10]                         # preset: label "D10" of a key ending in .roughness
    "fracture.roughness" = "self_affine"
    "fracture.rough_D" = 0.01
    "fracture.hurst" = 0.75
    "fracture.seed" = 1

    [Q."4e-06"]                             # presets also work per numeric value
    "run.t_end" = 2.0

    [analysis]                              # optional: how v_sec is computed (Eq 24)
    method = "arrival"                      # "arrival" | "window" | "increments" | "lsq"
    start_depth = 0.0                       # m below the inlet
    end_depth = 0.27                        # m; default: 0.9 x fracture.length of the case
    # t_start, t_end (s): optional time window; dry_as_zero = true

    [table]                                 # optional
    rows = "injection.Q"                    # default: the first all-numeric vary key
    aperture = 0.002                        # m; default: fracture.aperture of the cases
    width = 0.1                             # m; default: fracture.width of the cases
    # paper = {D10 = "D10"}                 # column label -> paper column (smooth, D10, D20)
    # paper_velocity_scale = 0.2817         # K_s(here)/K_s(paper): compare at equal q/K_s
    # replicates = "injection.seed"         # a vary key of repeats: cells average over it

With ``replicates``, that vary key makes no columns: each cell is the mean over its values
(v̄ and σ_v of each repeat averaged), and the tables add the sample standard deviation of
v̄ and of σ_v over the repeats (e.g. injection seeds), the error bars of one realisation.

Presets. Any top-level table other than the reserved ``base, name, vary, overrides, analysis,
table, presets`` is a preset group, named by a vary key's last component (``roughness``) or
by the full key (``["fracture.roughness".D10]``); ``[presets.<group>.<label>]`` works too.
A *string* value with a preset expands into the preset's keys only (the varied key itself is
set only if the preset sets it); a string without a preset, and every non-string value, sets
the varied key itself (a non-string value's preset, looked up by its label, is added). Keys
inside a preset may be quoted (``"fracture.rough_D"``) or nested (``[roughness.D10.fracture]``).

Case folders are named ``<short>=<label>_...`` in vary order, e.g. ``Q=4e-06_roughness=smooth``
(short: the key's last component, or the full key where two keys share one; labels of floats
use ``format(v, "g")``).

Each case is run like ``pysph-frac run --resume``: an interrupted case continues from its
latest checkpoint, and a case whose folder holds ``done.json`` (written atomically when it
finishes, with its front statistics) is skipped. A done case whose ``run.t_end`` has since
been raised is extended from its last checkpoint (the same as running it to the new end at
once); a done case whose other settings changed (the case's overrides, or the base scene
against the case's ``scene_resolved.toml``) stops the sweep before anything runs, with the
differences, as its results would no longer be the sweep's. The base scene's
``[analysis]`` section makes the scene add a
:class:`~pysph_frac.reporters.FrontTracker`, which writes ``front.csv`` in each case
folder.

At the end (or with ``report_only``) :func:`assemble_tables` writes, in the sweep folder,
``table1.csv``/``table1.md`` (rows Q; v̄ and σ_v per column, Eq 25), ``table2.csv``/
``table2.md`` (q = Q/(bd) and v* = v̄/b, Eqs 26-27, with the power-law fit v* = C q^p per
column) and ``fits.json``, beside the paper's values (:data:`PAPER_TABLE1`,
:data:`PAPER_TABLE2`).
"""

from .runner import (  # noqa: F401
    Runner,
    case_front,
    case_status,
    done_case_change,
    load_manifest,
    run_sweep,
    scene_runner,
    scene_validator,
)
from .spec import (  # noqa: F401
    DONE,
    END_FRACTION,
    MANIFEST,
    Case,
    Sweep,
    SweepError,
    case_name,
    expand_cases,
    load_sweep,
    sweep_from_dict,
)
from .tables import CaseResult, assemble_tables, collect_results  # noqa: F401

__all__ = [
    "DONE",
    "END_FRACTION",
    "MANIFEST",
    "Case",
    "CaseResult",
    "Sweep",
    "SweepError",
    "assemble_tables",
    "case_front",
    "case_name",
    "case_status",
    "collect_results",
    "expand_cases",
    "load_manifest",
    "load_sweep",
    "run_sweep",
    "scene_runner",
    "scene_validator",
    "sweep_from_dict",
]
