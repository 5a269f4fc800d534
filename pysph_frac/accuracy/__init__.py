"""What accuracy costs in time: benchmarks with known answers at varied numerical
settings (:mod:`.cases`) and the study that runs them (:mod:`.study`,
``pysph-frac accuracy``)."""

from .cases import BENCHMARKS, hydrostatic, poiseuille, shear_wave
from .study import convergence_order, pareto, plan, run_study

__all__ = ["BENCHMARKS", "convergence_order", "hydrostatic", "pareto", "plan", "poiseuille",
           "run_study", "shear_wave"]
