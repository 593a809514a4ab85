"""Weight solvers (irl.solvers) on small hand-made feature expectations with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from irl.solvers import SOLVERS, get_solver, margin, max_margin, projection, svm
from swarm_envs.errors import DesignError

ALL = sorted(SOLVERS)


@pytest.mark.parametrize("name", ALL)
def test_one_mu(name):
    w, t = SOLVERS[name](np.array([1.0, 0.0]), np.array([[0.0, 0.0]]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-6)
    assert t == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_two_symmetric_mus(name):
    # mu_E above two mus placed symmetrically: w points straight up, t = 1.
    w, t = SOLVERS[name](np.array([0.0, 1.0]), np.array([[1.0, 0.0], [-1.0, 0.0]]))
    np.testing.assert_allclose(w, [0.0, 1.0], atol=1e-6)
    assert t == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_unit_norm_and_scale_invariance(name):
    rng = np.random.default_rng(3)
    mus = rng.uniform(0, 0.5, (8, 30))
    mu_e = rng.uniform(0, 0.5, 30) + 0.4
    w, t = SOLVERS[name](mu_e, mus)
    assert np.linalg.norm(w) == pytest.approx(1.0)
    w_small, t_small = SOLVERS[name](mu_e * 1e-3, mus * 1e-3)  # features of a small scale
    np.testing.assert_allclose(w_small, w, atol=1e-5)
    assert t_small == pytest.approx(t * 1e-3, rel=1e-4)


def test_svm_and_max_margin_agree_when_separable():
    # With one positive point the hard-margin SVM and the max-margin QP find the same w and t.
    rng = np.random.default_rng(0)
    for m in (1, 3, 12):
        mus = rng.uniform(0, 0.5, (m, 20))
        mu_e = rng.uniform(0, 0.5, 20) + 0.3
        w1, t1 = svm(mu_e, mus)
        w2, t2 = max_margin(mu_e, mus)
        np.testing.assert_allclose(w1, w2, atol=1e-6)
        assert t1 == pytest.approx(t2, rel=1e-6)
        assert t2 == pytest.approx(margin(w2, mu_e, mus))


def test_max_margin_known_solution():
    # d_j = mu_E - mu_j = (2, 0) and (0, 2): the hull's point nearest the origin is (1, 1).
    w, t = max_margin(np.array([2.0, 2.0]), np.array([[0.0, 2.0], [2.0, 0.0]]))
    np.testing.assert_allclose(w, [2**-0.5, 2**-0.5], atol=1e-6)
    assert t == pytest.approx(2**0.5, abs=1e-6)


def test_not_separable():
    # mu_E inside the hull of the mus: max-margin and projection report t = 0 with w = 0.
    mus = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]])
    mu_e = np.array([1.0, 0.5])
    for solver in (max_margin, projection):
        w, t = solver(mu_e, mus)
        assert t == 0.0 and not w.any()
    w, t = svm(mu_e, mus)  # the soft-margin SVM still gives a direction, with a negative margin
    assert np.linalg.norm(w) == pytest.approx(1.0) and t < 0


def test_projection_follows_abbeel_and_ng():
    mu_e = np.array([0.0, 1.0])
    mus = np.array([[1.0, 0.0], [-1.0, 0.0]])
    # mu_bar_0 = mu_0; mu_bar_1 = projection of mu_E on the line through mu_bar_0 and mu_1 = (0, 0).
    w, t = projection(mu_e, mus[:1])
    np.testing.assert_allclose(w, np.array([-1.0, 1.0]) / 2**0.5)
    assert t == pytest.approx(2**0.5)
    w, t = projection(mu_e, mus)
    np.testing.assert_allclose(w, [0.0, 1.0], atol=1e-12)
    assert t == pytest.approx(1.0)
    # The order matters: the projection method depends on the history, not on the set.
    mus3 = np.array([[2.0, 0.0], [-1.0, 0.5], [0.5, -0.5]])
    assert projection(mu_e, mus3)[1] == pytest.approx(0.46499055)
    assert projection(mu_e, mus3[::-1])[1] == pytest.approx(0.84606046)


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        svm(np.zeros(3), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        projection(np.zeros(2), np.array([[np.nan, 0.0]]))
    with pytest.raises(DesignError, match="Did you mean 'svm'"):
        get_solver("svn")
