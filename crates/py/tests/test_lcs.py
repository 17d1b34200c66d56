"""The LCS: model.json in and out, Θ, prediction, the violation loss and its gradient."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lcsrl


def test_model_json_round_trip(model_path, tmp_path):
    m = lcsrl.Lcs.load(model_path)
    assert (m.nx, m.nu, m.nl) == (9, 6, 5)
    assert m.n_params == len(m.theta) == sum(n for _, n in m.theta_layout().values())
    out = tmp_path / "copy.json"
    m.save(out)
    again = lcsrl.Lcs.load(out)
    assert again == m
    np.testing.assert_array_equal(again.theta, m.theta)
    assert lcsrl.Lcs.from_json(m.to_json()) == m
    assert json.loads(out.read_text())["format"] == "lcsrl-lcs-v1"


def test_theta_layout_and_matrices(model_path):
    m = lcsrl.Lcs.load(model_path)
    mats = m.matrices()
    off, n = m.theta_layout()["A"]
    np.testing.assert_array_equal(m.theta[off:off + n].reshape(9, 9), mats["A"])
    g, h = mats["G"], mats["H"]
    np.testing.assert_allclose(mats["F"], g @ g.T + m.s * np.eye(m.nl) + h - h.T, atol=1e-14)
    th = m.theta.copy()
    th[0] += 1.0
    m2 = m.with_theta(th)
    assert m2.matrices()["A"][0, 0] == mats["A"][0, 0] + 1.0
    assert m.matrices()["A"][0, 0] == mats["A"][0, 0]  # the original is unchanged


def test_predict_solves_the_lcp(model_path):
    m = lcsrl.Lcs.load(model_path)
    rng = np.random.default_rng(0)
    x = rng.normal(scale=0.05, size=(20, 9))
    u = rng.normal(scale=0.01, size=(20, 6))
    xn, lam = m.predict(x, u)
    assert xn.shape == (20, 9) and lam.shape == (20, 5)
    M = m.matrices()
    for k in range(20):
        w = M["D"] @ x[k] + M["E"] @ u[k] + M["F"] @ lam[k] + M["c"]
        assert lam[k].min() >= 0 and w.min() >= -1e-9
        assert abs(lam[k] @ w) <= 1e-9
        np.testing.assert_allclose(xn[k], M["A"] @ x[k] + M["B"] @ u[k] + M["C"] @ lam[k] + M["d"], atol=1e-12)
    one_x, one_lam = m.predict(x[3], u[3])
    np.testing.assert_array_equal(one_x, xn[3])
    np.testing.assert_array_equal(one_lam, lam[3])


def test_violation_gradient_matches_finite_differences(model_path):
    m = lcsrl.Lcs.load(model_path)
    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.05, size=(50, 9))
    u = rng.normal(scale=0.01, size=(50, 6))
    xn, _ = m.predict(x, u)
    xn = xn + rng.normal(scale=1e-3, size=xn.shape)
    loss, grad = m.violation_loss_and_grad(x, u, xn)
    assert loss == m.violation_loss(x, u, xn)
    th = m.theta
    d = rng.normal(size=th.shape)
    h = 1e-6
    fd = (m.with_theta(th + h * d).violation_loss(x, u, xn)
          - m.with_theta(th - h * d).violation_loss(x, u, xn)) / (2 * h)
    assert fd == pytest.approx(grad @ d, rel=1e-5, abs=1e-9)


def test_random_models_are_seeded():
    a = lcsrl.Lcs.random(seed=3)
    assert a == lcsrl.Lcs.random(seed=3) and a != lcsrl.Lcs.random(seed=4)
    assert np.abs(a.theta).max() <= 1e-3
    assert not lcsrl.Lcs.random(scale=0).theta.any()


def test_bad_inputs_raise_clear_errors(model_path, tmp_path):
    m = lcsrl.Lcs.load(model_path)
    with pytest.raises(ValueError, match=r"x: expected shape \(9,\) or \(N, 9\), got \(4, 8\)"):
        m.predict(np.zeros((4, 8)), np.zeros((4, 6)))
    with pytest.raises(ValueError, match="same batching"):
        m.predict(np.zeros((4, 9)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="u: entry 2 is not finite"):
        m.predict(np.zeros(9), [0, 0, np.inf, 0, 0, 0])
    with pytest.raises(ValueError, match="same number of rows"):
        m.violation_loss(np.zeros((4, 9)), np.zeros((4, 6)), np.zeros((5, 9)))
    with pytest.raises(ValueError, match="x_next: entry .* is not finite"):
        m.violation_loss(np.zeros((1, 9)), np.zeros((1, 6)), np.full((1, 9), np.nan))
    with pytest.raises(ValueError, match=r"vio.gamma = -1: must be a finite number in \(0, "):
        m.violation_loss(np.zeros((1, 9)), np.zeros((1, 6)), np.zeros((1, 9)), gamma=-1.0)
    with pytest.raises(ValueError, match=r"theta: expected shape \(314,\)"):
        m.with_theta(np.zeros(3))
    with pytest.raises(ValueError, match="theta: entry 0 is not finite"):
        m.with_theta(np.r_[np.nan, np.zeros(m.n_params - 1)])
    with pytest.raises(OSError, match="reading .*missing.json"):
        lcsrl.Lcs.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "lcsrl-lcs-v1"}')
    with pytest.raises(ValueError, match="malformed model file"):
        lcsrl.Lcs.load(bad)


def test_absurd_sizes_and_unloadable_models_are_refused_before_they_are_made(tmp_path):
    # Each would abort the interpreter on allocation, or save a file Lcs.load refuses.
    with pytest.raises(ValueError, match="nx = 100000: at most 1000"):
        lcsrl.Lcs.random(nx=100000)
    with pytest.raises(ValueError, match="s = 0: must be positive"):
        lcsrl.Lcs.random(s=0.0)
    with pytest.raises(ValueError, match="num_envs = 1000000000: at most 4096"):
        lcsrl.RawVecEnv("cube", 10**9)
    with pytest.raises(ValueError, match="workers = 8: at most num_envs"):
        lcsrl.RawVecEnv("cube", 2, workers=8)
    # save writes into an existing folder; a missing one is named, not made.
    m = lcsrl.Lcs.random(seed=1)
    with pytest.raises(FileNotFoundError, match="no folder .*nowhere"):
        m.save(tmp_path / "nowhere" / "model.json")
    assert not (tmp_path / "nowhere").exists()
    m.save(tmp_path / "model.json")
    assert lcsrl.Lcs.load(tmp_path / "model.json") == m
