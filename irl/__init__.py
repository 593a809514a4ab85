"""Learning a swarm's objective from demonstrations (Demo-Cho, SPEC §5).

- ``irl.features``: feature maps phi (plain numpy; the paper's :func:`landmark_features`, :func:`concat`);
- ``irl.demonstrations``: the demonstration file format, its loader and validator, the shipped demos;
- ``irl.solvers``: the weight solvers ("svm", "projection", "max_margin");
- ``irl.apprenticeship``: the outer loop, :func:`learn`, around any designer and any feature map;
- ``irl.plots``: PNG pictures of a run (imported on demand: ``import irl.plots``).

Example::

    import irl
    from designers import chocolate
    from designers.evaluator import Evaluator
    from swarm_envs.mission import load_mission

    mission = load_mission("homing")
    demos = irl.load_demonstrations(irl.shipped_demonstrations("homing"), mission)
    with Evaluator(mission) as ev:
        result = irl.learn(mission, demos, irl.landmark_features(mission), chocolate.design, ev,
                           budget=10_000, iterations=50, seed=1, out_dir="runs/homing-demo")
"""

from irl.apprenticeship import (
    DEFAULT_INITIAL_CONTROLLER,
    ApprenticeshipConfig,
    ApprenticeshipResult,
    Designer,
    Evaluator,
    feature_expectation,
    learn,
)
from irl.demonstrations import (
    load_demonstrations,
    save_demonstrations,
    shipped_demonstrations,
    validate_demonstrations,
)
from irl.features import ConcatFeatures, FeatureMap, LandmarkFeatures, concat, landmark_features
from irl.solvers import SOLVERS, get_solver, max_margin, projection, svm

__all__ = [
    "ApprenticeshipConfig",
    "ApprenticeshipResult",
    "ConcatFeatures",
    "DEFAULT_INITIAL_CONTROLLER",
    "Designer",
    "Evaluator",
    "FeatureMap",
    "LandmarkFeatures",
    "SOLVERS",
    "concat",
    "feature_expectation",
    "get_solver",
    "landmark_features",
    "learn",
    "load_demonstrations",
    "max_margin",
    "projection",
    "save_demonstrations",
    "shipped_demonstrations",
    "svm",
    "validate_demonstrations",
]
