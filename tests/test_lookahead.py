"""One-step lookahead law: the maths of the model it minimizes, and the closed loop on the Panda."""
from __future__ import annotations

import importlib.util
import json
import math
import pathlib

import numpy as np
import pytest

from pinddp.errors import InputError
from pinddp.control import lookahead as la
from pinddp.bench import reaching

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "one_step_lookahead.py"

POSITION_POTENTIALS = [la.SmoothDistance(0.1), la.SmoothDistance(2.0), la.Distance(),
                       la.Distance(eps=0.05)]
VELOCITY_POTENTIALS = [la.DistanceSpeed(0.03), la.DistanceSpeed(0.5, eps=0.01)]


def _psi(potential, x, xd):
    return potential.value(x, xd) if potential.uses_velocity else potential.value(x)


def _model_from_docstring(potential, x, xd, h, lam):
    """m(u) written out from the module docstring, independently of quadratic_model."""
    if potential.uses_velocity:
        p0, g, H = potential.value(x, xd), potential.grad(x, xd), potential.hess(x, xd)

        def m(u):
            z = np.concatenate([h * xd + 0.5 * h * h * u, h * u])  # (d, e)
            return p0 + g @ z + 0.5 * z @ H @ z + 0.5 * lam * u @ u
    else:
        p0, g, H = potential.value(x), potential.grad(x), potential.hess(x)

        def m(u):
            d = h * xd + 0.5 * h * h * u
            return p0 + g @ d + 0.5 * d @ H @ d + 0.5 * lam * u @ u
    return m


def _fd_grad(f, u, step=1e-3):
    # central differences are exact (up to rounding) on a quadratic
    e = np.eye(u.size)
    return np.array([(f(u + step * e[i]) - f(u - step * e[i])) / (2 * step) for i in range(u.size)])


@pytest.mark.parametrize("potential", POSITION_POTENTIALS + VELOCITY_POTENTIALS, ids=repr)
def test_potential_derivatives_match_finite_differences(potential):
    rng = np.random.default_rng(3)
    n = 6 if potential.uses_velocity else 3
    for _ in range(5):
        z = rng.normal(scale=0.3, size=n)
        args = (z[:3], z[3:]) if potential.uses_velocity else (z,)
        f = lambda w: _psi(potential, w[:3], w[3:]) if potential.uses_velocity else potential.value(w)
        grad = lambda w: potential.grad(w[:3], w[3:]) if potential.uses_velocity else potential.grad(w)
        eps = 1e-6
        e = np.eye(n)
        g_fd = np.array([(f(z + eps * e[i]) - f(z - eps * e[i])) / (2 * eps) for i in range(n)])
        H_fd = np.array([(grad(z + eps * e[i]) - grad(z - eps * e[i])) / (2 * eps) for i in range(n)])
        np.testing.assert_allclose(potential.grad(*args), g_fd, atol=1e-7)
        np.testing.assert_allclose(potential.hess(*args), H_fd, atol=1e-5)


def test_smooth_distance_is_smooth_at_the_goal():
    psi = la.SmoothDistance(0.2)
    assert psi.value(np.zeros(3)) == pytest.approx(0.2 * math.log(2.0))
    np.testing.assert_allclose(psi.hess(np.zeros(3)), np.eye(3) / 0.2)
    np.testing.assert_allclose(psi.hess(np.array([1e-5, 0, 0])), np.eye(3) / 0.2, rtol=1e-6)
    assert psi.value(np.array([50.0, 0, 0])) == pytest.approx(50.0)  # |x| far away, no overflow


@pytest.mark.parametrize("potential", POSITION_POTENTIALS + VELOCITY_POTENTIALS, ids=repr)
def test_acceleration_zeroes_the_gradient_of_the_documented_model(potential):
    rng = np.random.default_rng(7)
    for _ in range(10):
        x, xd = rng.normal(scale=0.3, size=3), rng.normal(scale=0.5, size=3)
        h, lam = rng.uniform(0.05, 0.6), 10 ** rng.uniform(-4, 0)
        u = la.lookahead_acceleration(potential, x, xd, h, lam)
        m = _model_from_docstring(potential, x, xd, h, lam)
        # the model's gradient has entries of size ~ h^2/2 |g| + lam |u|
        scale = 0.5 * h * h + lam * np.linalg.norm(u)
        assert np.linalg.norm(_fd_grad(m, u)) <= 1e-8 * scale
        for _ in range(5):  # a minimum, not only a stationary point
            assert m(u) <= m(u + rng.normal(scale=0.1 + np.linalg.norm(u), size=3)) + 1e-15
        # quadratic_model is the same function
        qm = la.quadratic_model(potential, x, xd, h, lam)
        for w in (u, rng.normal(size=3)):
            assert qm.value(w) == pytest.approx(m(w), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("potential", POSITION_POTENTIALS, ids=repr)
def test_position_potentials_follow_the_closed_form(potential):
    rng = np.random.default_rng(11)
    for _ in range(10):
        x, xd = rng.normal(scale=0.3, size=3), rng.normal(scale=0.5, size=3)
        h, lam = rng.uniform(0.05, 0.6), 10 ** rng.uniform(-4, 0)
        g, H = potential.grad(x), potential.hess(x)
        A = 0.5 * h * h * H + 2 * lam / h**2 * np.eye(3)
        np.testing.assert_allclose(la.lookahead_acceleration(potential, x, xd, h, lam),
                                   -np.linalg.solve(A, g + h * H @ xd), rtol=1e-10, atol=1e-12)


def test_model_is_the_second_order_expansion_of_the_potential():
    # psi(x + d) - model = O(|d|^3): halving h (so d) cuts the error about 8x
    rng = np.random.default_rng(5)
    for potential in POSITION_POTENTIALS + VELOCITY_POTENTIALS:
        x, xd, u = rng.normal(scale=0.3, size=3), rng.normal(scale=0.5, size=3), rng.normal(size=3)
        errors = []
        for h in (0.04, 0.02):
            x1, xd1 = x + h * xd + 0.5 * h * h * u, xd + h * u
            exact = _psi(potential, x1, xd1) + 0.5 * 1e-3 * u @ u
            errors.append(abs(exact - la.quadratic_model(potential, x, xd, h, 1e-3).value(u)))
        assert errors[1] < errors[0] / 6.0


def test_distance_velocity_damping_is_orthogonal_and_falls_as_one_over_distance():
    rng = np.random.default_rng(2)
    psi = la.Distance()
    for h, lam in ((0.2, 0.002), (0.3, 0.05), (0.05, 10.0)):
        c = 2 * lam / h**2
        for _ in range(5):
            x, xd = rng.normal(scale=0.2, size=3), rng.normal(size=3)
            parts = []
            for scale in (1.0, 2.0):
                xs = scale * x
                r, xh = np.linalg.norm(xs), xs / np.linalg.norm(xs)
                w = (la.lookahead_acceleration(psi, xs, xd, h, lam)
                     - la.lookahead_acceleration(psi, xs, np.zeros(3), h, lam))
                assert abs(w @ xh) <= 1e-12 * np.linalg.norm(w) + 1e-15
                P = np.eye(3) - np.outer(xh, xh)
                np.testing.assert_allclose(w, -h * P @ xd / (0.5 * h * h + c * r), rtol=1e-9)
                # the velocity-free part pushes straight at the goal with h^2/(2 lam)
                np.testing.assert_allclose(la.lookahead_acceleration(psi, xs, np.zeros(3), h, lam),
                                           -xh / c, rtol=1e-10)
                parts.append(w)
            r = np.linalg.norm(x)
            ratio = np.linalg.norm(parts[0]) / np.linalg.norm(parts[1])
            assert ratio == pytest.approx((0.5 * h * h + 2 * c * r) / (0.5 * h * h + c * r), rel=1e-9)
            if c * r > 1e4 * h * h:  # large lam/h: 1/|x| law
                assert ratio == pytest.approx(2.0, rel=1e-4)


@pytest.mark.parametrize("gamma, moves", [(0.05, True), (0.09, True), (0.11, False), (0.3, False)])
def test_speed_term_stalls_the_approach_when_gamma_exceeds_half_h(gamma, moves):
    h, lam = 0.2, 0.002
    x = np.array([0.1, 0.2, -0.05])
    xh = x / np.linalg.norm(x)
    xd = -0.4 * xh  # heading straight for the goal
    u = la.lookahead_acceleration(la.DistanceSpeed(gamma), x, xd, h, lam)
    np.testing.assert_allclose(u, -(1 - 2 * gamma / h) * h * h / (2 * lam) * xh, rtol=1e-9)
    assert (u @ xh < 0) == moves


def test_bad_input_raises_input_error():
    psi = la.SmoothDistance()
    with pytest.raises(InputError, match="h"):
        la.lookahead_acceleration(psi, np.ones(3), np.zeros(3), 0.0, 1.0)
    with pytest.raises(InputError, match="lam"):
        la.lookahead_acceleration(psi, np.ones(3), np.zeros(3), 0.1, -1.0)
    with pytest.raises(InputError, match="xd"):
        la.lookahead_acceleration(psi, np.ones(3), np.zeros(2), 0.1, 1.0)
    with pytest.raises(InputError, match="finite"):
        la.lookahead_acceleration(psi, [np.nan, 0, 0], np.zeros(3), 0.1, 1.0)
    with pytest.raises(InputError, match="eps"):
        la.lookahead_acceleration(la.Distance(), np.zeros(3), np.ones(3), 0.1, 1.0)
    with pytest.raises(InputError, match="xd = 0"):
        la.lookahead_acceleration(la.DistanceSpeed(0.05), np.ones(3), np.zeros(3), 0.1, 1.0)
    with pytest.raises(InputError, match="length_scale"):
        la.SmoothDistance(0.0)
    with pytest.raises(InputError, match="kp"):
        la.CartesianPD(-1.0)
    with pytest.raises(InputError, match="frame"):
        reaching.panda_setup(frame="panda_hand_tpc")


def test_control_does_not_depend_on_the_bench():
    """pinddp.bench.reaching builds on pinddp.control.lookahead, never the other way round."""
    assert not hasattr(la, "ReachingMetrics") and not hasattr(la, "compare_controllers")
    with pytest.raises(AttributeError, match="no_such_name"):
        la.no_such_name  # noqa: B018


@pytest.fixture(scope="module")
def panda():
    return reaching.panda_setup()


def test_arm_realizes_the_commanded_task_acceleration(panda):
    # computed torque: J qdd + Jdot v equals the law's output up to the DLS damping
    commands = []

    def law(x, xd):
        commands.append(la.CartesianPD(30.0)(x, xd))
        return commands[-1]

    q, v = reaching.random_starts(panda, n=1, seed=4, joint_speed=0.8)[0]
    run = reaching.simulate_reaching(panda, law, q, v, duration=0.3)
    assert run.metrics.saturated_steps == 0
    cmd = np.array(commands)
    assert np.max(np.linalg.norm(run.accs - cmd, axis=1)) <= 1e-3 * np.max(np.linalg.norm(cmd, axis=1))


def test_closed_loop_reaches_the_goal_with_the_default_tuning(panda):
    law = la.LookaheadLaw()
    for q, v in reaching.random_starts(panda, n=4, seed=1):
        run = reaching.simulate_reaching(panda, law, q, v, duration=3.0)
        assert run.metrics.final_error < 1e-3
        assert run.metrics.time_to_1mm < 3.0
        assert run.metrics.saturated_steps == 0


def test_pd_tuning_rule_matches_the_peak_acceleration(panda):
    starts = reaching.random_starts(panda, n=2, seed=3)
    comp = reaching.compare_controllers(panda, starts=starts, duration=1.0)
    assert comp.pd_law.kd == pytest.approx(2 * math.sqrt(comp.pd_law.kp))
    peak_la = max(r.metrics.peak_acceleration for r in comp.lookahead)
    peak_pd = max(r.metrics.peak_acceleration for r in comp.pd)
    assert peak_pd == pytest.approx(peak_la, rel=0.02)


def _example():
    spec = importlib.util.spec_from_file_location("one_step_lookahead", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_main_runs_headless_and_writes_outputs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    example = _example()
    out_json, out_html = tmp_path / "lookahead.json", tmp_path / "lookahead.html"
    assert example.main(["--starts", "2", "--duration", "2.5", "--json", str(out_json),
                         "--html", str(out_html)]) == 0
    printed = capsys.readouterr().out
    assert "lookahead smooth" in printed and "PD kp=" in printed and "winner" in printed
    doc = json.loads(out_json.read_text())
    assert len(doc["lookahead"]) == len(doc["pd"]) == 2
    assert set(doc["winners"]) >= {"final_error", "time_to_1mm", "max_line_deviation",
                                   "peak_acceleration"}
    assert doc["settings"]["kd"] == pytest.approx(2 * math.sqrt(doc["settings"]["kp"]))
    assert out_html.stat().st_size > 1000
    assert "<svg" in out_html.read_text(encoding="utf-8")


def test_example_svg_fallback_page(tmp_path, panda):
    example = _example()
    comp = reaching.compare_controllers(panda, starts=reaching.random_starts(panda, n=1, seed=0), duration=0.3)
    page = tmp_path / "fallback.html"
    example.write_svg_html(page, comp, "table")
    text = page.read_text(encoding="utf-8")
    assert text.count("<svg") == 3 and "<polyline" in text
