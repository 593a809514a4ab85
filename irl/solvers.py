"""Weight solvers of apprenticeship learning: w from mu_E and the feature expectations found so far.

Every solver has the signature::

    solver(mu_e: ndarray (k,), mus: ndarray (m, k)) -> (w: ndarray (k,), t: float)

``mus`` holds mu_0, ..., mu_{m-1} in the order they were found (the projection method needs that
order). ``w`` has unit L2 norm, except that it is the zero vector when mu_E cannot be separated
from the mus at all (t = 0: the demonstrations are already matched). Every solver is a pure
function of its inputs, so a resumed apprenticeship run recomputes exactly the same weights.

- ``svm`` (the paper, SPEC §5): a linear support vector machine with an intercept separating mu_E
  (label +1) from every mu_j (label -1), classes balanced, w = its coefficients scaled to unit
  norm, t = min_j w . (mu_E - mu_j).
- ``projection``: Abbeel and Ng's projection method, w = mu_E - mu_bar, t = ||mu_E - mu_bar||.
- ``max_margin``: Abbeel and Ng's exact max-margin program, max t s.t. w . mu_E >= w . mu_j + t,
  ||w||_2 <= 1 (no intercept).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from swarm_envs.errors import DesignError, did_you_mean

__all__ = ["Solver", "SOLVERS", "get_solver", "svm", "projection", "max_margin", "margin"]

Solver = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, float]]

# Below this norm a weight vector is treated as zero (mu_E is matched; no direction to improve in).
_ZERO = 1e-12


def _check(mu_e: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu_e = np.asarray(mu_e, dtype=float)
    mus = np.asarray(mus, dtype=float)
    if mu_e.ndim != 1:
        raise ValueError(f"mu_e must be a vector of shape (k,); got shape {mu_e.shape}.")
    if mus.ndim == 1:
        mus = mus[None]
    if mus.ndim != 2 or mus.shape[1] != mu_e.shape[0] or mus.shape[0] == 0:
        raise ValueError(
            f"mus must be an array of shape (m, k) with m >= 1 and k = {mu_e.shape[0]} (the length of mu_e); "
            f"got shape {mus.shape}."
        )
    if not (np.isfinite(mu_e).all() and np.isfinite(mus).all()):
        raise ValueError("mu_e and mus must be finite; got NaN or infinity.")
    return mu_e, mus


def margin(w: np.ndarray, mu_e: np.ndarray, mus: np.ndarray) -> float:
    """t = min_j w . (mu_E - mu_j) for weights w (k,), mu_E (k,) and mus (m, k)."""
    return float(np.min((np.asarray(mu_e) - np.asarray(mus)) @ np.asarray(w)))


def _unit(w: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(w))
    return w / n if n > _ZERO else np.zeros_like(w)


def svm(
    mu_e: np.ndarray, mus: np.ndarray, *, C: float = 1e4, tol: float = 1e-8, max_iter: int = 1_000_000
) -> tuple[np.ndarray, float]:
    """Linear SVM separating mu_E (+1) from every mu_j (-1); w = coef / ||coef||, t = min_j w.(mu_E - mu_j).

    ``SVC(kernel="linear")`` (libsvm) solves the exact soft-margin dual with an unpenalised
    intercept; ``LinearSVC`` (liblinear) would penalise the intercept and so bias w. A large ``C``
    (default 1e4) makes it hard-margin-like: when mu_E is separable from the mus no slack is used
    and w is the max-margin direction. ``class_weight="balanced"`` weighs the single +1 point as
    much as all the -1 points together, which matters only when they cannot be separated.
    The data are centred and scaled to unit size before fitting, so that ``C`` is large whatever
    the features' scale; ``tol`` is libsvm's stopping tolerance (tighter than its 1e-3 default).
    When mu_E is separable, this hard-margin SVM and :func:`max_margin` give the same w and t:
    with one positive point both find the point h of the hull of the mus nearest to mu_E, and
    w = (mu_E - h) / ||mu_E - h||. They differ only when mu_E is not separable.
    """
    # Imported here: scikit-learn takes half a second to import, and worker processes that unpickle
    # a feature map import the irl package without ever solving for w.
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.svm import SVC

    mu_e, mus = _check(mu_e, mus)
    X = np.vstack([mu_e[None], mus])
    y = np.r_[1, -np.ones(len(mus), dtype=int)]
    # Centre (the intercept absorbs it) and scale to unit size: the hard-margin direction does not
    # change, and "large C" then means the same whatever the features' scale.
    X = X - X.mean(0)
    X = X / max(float(np.abs(X).max()), _ZERO)
    clf = SVC(kernel="linear", C=C, tol=tol, class_weight="balanced", max_iter=max_iter)
    with warnings.catch_warnings():
        # Non-separable data at large C may stop at max_iter; the direction is still usable.
        warnings.simplefilter("ignore", ConvergenceWarning)
        clf.fit(X, y)
    w = _unit(np.asarray(clf.coef_, dtype=float).ravel())
    return w, margin(w, mu_e, mus)


def projection(mu_e: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, float]:
    """Abbeel and Ng's projection method, recomputed from the ordered history mu_0 .. mu_{m-1}.

    mu_bar_0 = mu_0; mu_bar_i = the point of the line through mu_bar_{i-1} and mu_i nearest to
    mu_E (the orthogonal projection of mu_E onto it); w = mu_E - mu_bar_{m-1}, t = ||w||, and w is
    returned with unit norm. Recomputing mu_bar from the whole ordered history (instead of keeping
    it in a stateful object) makes a resumed run give the same w.
    """
    mu_e, mus = _check(mu_e, mus)
    mu_bar = mus[0].copy()
    for mu in mus[1:]:
        step = mu - mu_bar
        denom = float(step @ step)
        if denom > _ZERO**2:  # mu_i == mu_bar: the line is a point, nothing to project on
            mu_bar = mu_bar + (step @ (mu_e - mu_bar)) / denom * step
    w = mu_e - mu_bar
    t = float(np.linalg.norm(w))
    return _unit(w), (t if t > _ZERO else 0.0)


def max_margin(mu_e: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, float]:
    """Abbeel and Ng's exact max-margin program: max_{t, w} t s.t. w . (mu_E - mu_j) >= t for all j, ||w||_2 <= 1.

    Solved as its dual, the equivalent hard-margin SVM through the origin: with D the rows
    mu_E - mu_j, find the point of the convex hull of the rows nearest to the origin,
    lambda* = argmin ||D^T lambda||^2 over the simplex (a small convex QP, SciPy's SLSQP). Then
    w = D^T lambda* / ||D^T lambda*|| and t = min_j w . (mu_E - mu_j) = ||D^T lambda*||. When the
    origin lies in the hull (mu_E is a mixture of the mus' directions) the optimum is t = 0 with
    w = 0: the demonstrations are matched and the loop should stop.
    """
    from scipy.optimize import minimize  # imported here, as in svm

    mu_e, mus = _check(mu_e, mus)
    D = mu_e - mus  # (m, k)
    m = len(D)
    # Scale to unit size so SLSQP's tolerances mean the same for any feature scale.
    scale = float(np.abs(D).max())
    if scale <= _ZERO:
        return np.zeros_like(mu_e), 0.0
    G = (D / scale) @ (D / scale).T
    res = minimize(
        lambda lam: lam @ G @ lam,
        np.full(m, 1.0 / m),
        jac=lambda lam: 2.0 * G @ lam,
        bounds=[(0.0, None)] * m,
        constraints=[{"type": "eq", "fun": lambda lam: lam.sum() - 1.0, "jac": lambda lam: np.ones(m)}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    lam = np.clip(res.x, 0.0, None)
    lam /= lam.sum()
    w = _unit(D.T @ lam)
    t = margin(w, mu_e, mus) if w.any() else 0.0
    if t <= 1e-9 * scale:  # the origin is (numerically) inside the hull: no separating direction
        return np.zeros_like(mu_e), 0.0
    return w, t


SOLVERS: dict[str, Solver] = {"svm": svm, "projection": projection, "max_margin": max_margin}


def get_solver(name: str) -> Solver:
    """The solver registered under ``name`` (one of ``SOLVERS``)."""
    if name not in SOLVERS:
        raise DesignError(
            f"Unknown weight solver {name!r}; the solvers are {sorted(SOLVERS)}.{did_you_mean(name, list(SOLVERS))}"
        )
    return SOLVERS[name]
