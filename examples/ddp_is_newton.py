"""DDP is Newton's method, solved by a Riccati recursion: the steps side by side with dense algebra.

    python examples/ddp_is_newton.py [--T 10] [--point-iters 2] [--seed 0] [--json OUT.json] [--quiet]

On the bundled talos_arm task (horizon cut to T = 10 knots) each step is computed twice,
at the iterate after --point-iters Gauss-Newton DDP iterations from the default guess
(feasible, not optimal, exact Newton model convex): by the shared Riccati backward pass
(`pinddp.core.backward.backward_pass`, regularization 0, then the linear rollout of
du = k + K dx) and densely, by assembling and solving the whole stacked problem:

1. Gauss-Newton DDP (iLQR) vs the Newton step of the stacked quadratic model in the
   controls (`pinddp.bench.dense.ddp_step` vs `pinddp.bench.dense.newton_step`), and vs the KKT
   system over all (dx_0..dx_T, du_0..du_T-1) with the linearized dynamics as
   equalities (the multiple-shooting form, built here). Same numbers up to round-off.
2. FDDP at a trajectory with gaps (the states perturbed) vs the same two dense steps,
   the gaps now in the dynamics equalities: the multiple-shooting (SQP) Newton step.
3. Exact Newton on the single-shooting cost J(U): full cost Hessians plus the dynamics'
   second derivatives weighted by the costates lam_t = Lx_t + Fx_t^T lam_t+1, vs the
   Riccati pass fed with lam . f''. Same numbers. Second-order DDP weights f'' by the
   value gradient Vx' instead, which differs from lam away from the optimum: its step
   is not Newton's, but the difference shrinks faster than the step along the iterates
   (printed next to Gauss-Newton's, whose distance to Newton shrinks only like the step).

Second derivatives (f'' and the full cost Hessians) are the central differences of the
analytic first derivatives (`pinddp.solvers.ddp.SecondOrderModel`, as DDP's second-order
mode uses them), the same on both sides. Sections 1-2 use the Gauss-Newton cost Hessians
the models provide. Finally, the three solvers run on the same task from the
default initial guess and their iteration counts are printed.
"""
from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
import tomllib
import types

import numpy as np

try:
    import pinddp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import pinddp  # noqa: E402
from pinddp.tasks.outputs import atomic_write_text  # noqa: E402
from pinddp.bench import dense  # noqa: E402
from pinddp.core.backward import RiccatiBuffers, backward_pass  # noqa: E402
from pinddp.solvers.ddp import SecondOrderModel  # noqa: E402
from pinddp.tasks.loader import load_task  # noqa: E402

log = logging.getLogger("ddp_is_newton")


# ----------------------------------------------------------------------------- Riccati side
def riccati_step(data, second_order=None) -> np.ndarray:
    """dU (T, nu) of one backward pass at regularization 0 on the derivatives in `data`
    (a feasible point: no gaps), rolled out on the linearized dynamics from dx_0 = 0.
    `pinddp.bench.dense.ddp_step` does this with the problem's own (Gauss-Newton) derivatives;
    here `data` may carry other Hessians and `second_order` a contraction callback
    (t, lam) -> (Hxx, Hxu, Huu), which ddp_step does not take."""
    T, ndx, nu = data.Fu.shape
    fs = np.zeros((T + 1, ndx))
    R = RiccatiBuffers.allocate(T, ndx, nu)
    fail = backward_pass(data.Fx, data.Fu, data.Lx, data.Lu, data.Lxx, data.Lxu, data.Luu, fs, 0.0, R,
                         second_order)
    if fail >= 0:
        raise pinddp.SolverError(f"Quu is not positive definite at knot {fail} (regularization 0)")
    dU = np.zeros((T, nu))
    dx = np.zeros(ndx)
    for t in range(T):
        dU[t] = R.k[t] + R.K[t] @ dx
        dx = data.Fx[t] @ dx + data.Fu[t] @ dU[t]
    return dU


# ----------------------------------------------------------------------------- dense side
def kkt_step(data, gaps: bool = False) -> np.ndarray:
    """dU (T, nu) from the dense KKT system of the stacked LQ problem, states kept as
    unknowns (the multiple-shooting form; `pinddp.bench.dense` eliminates them instead).

    Unknowns w = (dx_0..dx_T, du_0..du_T-1); minimize sum_t 1/2 z_t^T [[Lxx Lxu] [Lux Luu]]
    z_t + [Lx Lu] z_t + terminal, z_t = (dx_t, du_t), subject to dx_0 = fs_0 and
    dx_t+1 - Fx_t dx_t - Fu_t du_t = fs_t+1 (fs = 0 without gaps)."""
    T, ndx, nu = data.Fu.shape
    nX = (T + 1) * ndx
    n = nX + T * nu
    m = (T + 1) * ndx
    H, g = np.zeros((n, n)), np.zeros(n)
    C, c = np.zeros((m, n)), np.zeros(m)
    fs = data.fs if gaps else np.zeros_like(data.fs)

    def xi(t):
        return slice(t * ndx, (t + 1) * ndx)

    def ui(t):
        return slice(nX + t * nu, nX + (t + 1) * nu)

    for t in range(T + 1):
        H[xi(t), xi(t)] = data.Lxx[t]
        g[xi(t)] = data.Lx[t]
    C[xi(0), xi(0)] = np.eye(ndx)
    c[xi(0)] = fs[0]
    for t in range(T):
        H[xi(t), ui(t)] = data.Lxu[t]
        H[ui(t), xi(t)] = data.Lxu[t].T
        H[ui(t), ui(t)] = data.Luu[t]
        g[ui(t)] = data.Lu[t]
        rows = xi(t + 1)
        C[rows, xi(t + 1)] = np.eye(ndx)
        C[rows, xi(t)] = -data.Fx[t]
        C[rows, ui(t)] = -data.Fu[t]
        c[rows] = fs[t + 1]
    K = np.block([[H, C.T], [C, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([-g, c]))
    return sol[nX:n].reshape(T, nu)


def costates(data) -> np.ndarray:
    """lam (T+1, ndx): lam_T = Lx_T, lam_t = Lx_t + Fx_t^T lam_t+1 (the gradient of the
    cost-to-go along a fixed control sequence: the adjoint of single shooting)."""
    T = data.Fu.shape[0]
    lam = np.zeros_like(data.Lx)
    lam[T] = data.Lx[T]
    for t in range(T - 1, -1, -1):
        lam[t] = data.Lx[t] + data.Fx[t].T @ lam[t + 1]
    return lam


def exact_newton_lq(problem, data, so, xs, us):
    """(dU (T, nu), gradient (T nu,), Hessian (T nu, T nu)) of the exact Newton step on
    J(U) at the rollout (xs, us): the dense Gauss-Newton model of `pinddp.bench.dense` plus, at
    every knot, Z_t^T (full - Gauss-Newton cost Hessian + lam_t+1 . f''_t) Z_t, with
    Z_t = d(dx_t, du_t)/dU. `data` holds the problem's derivatives at (xs, us), `so` a
    `SecondOrderModel` computed there."""
    lq = dense.single_shooting_lq(problem, xs, us)
    T, ndx, nu = lq.T, lq.ndx, lq.nu
    G = lq.G.reshape(T + 1, ndx, T * nu)
    lam = costates(data)
    H = lq.H + G[T].T @ (so.Lxx[T] - data.Lxx[T]) @ G[T]
    for t in range(T):
        Z = np.zeros((ndx + nu, T * nu))
        Z[:ndx] = G[t]
        Z[ndx:, t * nu:(t + 1) * nu] = np.eye(nu)
        Hxx, Hxu, Huu = so.contraction(t, lam[t + 1])
        D = np.block([[so.Lxx[t] - data.Lxx[t] + Hxx, so.Lxu[t] - data.Lxu[t] + Hxu],
                      [(so.Lxu[t] - data.Lxu[t] + Hxu).T, so.Luu[t] - data.Luu[t] + Huu]])
        H += Z.T @ D @ Z
    H = 0.5 * (H + H.T)
    return -np.linalg.solve(H, lq.g).reshape(T, nu), lq.g, H


# ----------------------------------------------------------------------------- the task
def talos_task(T: int):
    path = pinddp.bundled_tasks()["talos_arm"]
    doc = tomllib.loads(path.read_text())
    doc["problem"]["T"] = int(T)
    for cost in doc["cost"]:  # fixed here: the catalogue's tuning may change, this example's problem does not
        if cost["kind"] == "frame_placement":
            cost["terminal_weight"] = 1000.0
    doc["name"] = f"talos_arm_T{T}"
    return load_task(doc)


def exact_newton(problem, data, xs, us) -> dict:
    """Section 3 at the feasible point (xs, us), `data` linearized there: the exact Newton
    step on J(U) densely and by Riccati with costates, second-order DDP, Gauss-Newton."""
    so = SecondOrderModel(problem)  # f'' and the full cost Hessians, same on both sides
    so.compute(xs, us)
    exact = types.SimpleNamespace(Fx=data.Fx, Fu=data.Fu, Lx=data.Lx, Lu=data.Lu, fs=data.fs,
                                  Lxx=so.Lxx, Lxu=so.Lxu, Luu=so.Luu)
    lam = costates(data)
    d_newton, grad, H = exact_newton_lq(problem, data, so, xs, us)
    d_newton_ric = riccati_step(exact, second_order=lambda t, vx: so.contraction(t, lam[t + 1]))
    d_ddp2 = riccati_step(exact, second_order=so.contraction)  # what DDP(second_order=True) does
    d_gn = dense.ddp_step(problem, xs, us)
    return {"max_abs_dU": float(np.abs(d_newton).max()),
            "riccati_with_costates_vs_dense": float(np.abs(d_newton_ric - d_newton).max()),
            "second_order_ddp_vs_dense": float(np.abs(d_ddp2 - d_newton).max()),
            "gauss_newton_vs_dense": float(np.abs(d_gn - d_newton).max()),
            "hessian_min_eig": float(np.linalg.eigvalsh(H).min()),
            "gradient_norm": float(np.linalg.norm(grad))}


def compare_steps(T: int = 10, seed: int = 0, point_iters: int = 2, table_iters=range(2, 7)) -> dict:
    """The step comparisons (module docstring, 1-3); max abs differences in dU [N m]."""
    problem = talos_task(T).build_problem()
    st, nu = problem.state, problem.nu
    data = problem.create_data()

    def iterate(k):
        # a feasible point, not optimal; at the default guess and after one iteration the
        # exact Hessian of J(U) is indefinite (no Newton step), from two on it is convex
        r = pinddp.DDP(problem, max_iter=k).solve()
        problem.calc_diff(data, r.xs, r.us)
        return r.xs, r.us

    xs, us = iterate(point_iters)
    out = {"T": T, "nu": nu, "ndx": st.ndx, "point_iters": point_iters, "cost_at_point": float(data.cost.sum())}

    # 1. Gauss-Newton DDP vs the dense Newton step (pinddp.bench.dense) and the KKT system
    d_ric = dense.ddp_step(problem, xs, us)
    d_newton = dense.newton_step(problem, xs, us)
    d_kkt = kkt_step(data)
    out["gauss_newton"] = {"max_abs_dU": float(np.abs(d_newton).max()),
                           "ddp_vs_newton": float(np.abs(d_ric - d_newton).max()),
                           "ddp_vs_kkt": float(np.abs(d_ric - d_kkt).max())}
    # 3. exact Newton
    out["exact_newton"] = exact_newton(problem, data, xs, us)
    # 2. FDDP at a gapped trajectory vs the KKT system with the gaps
    rng = np.random.default_rng(seed)
    xs_gap = xs + rng.normal(scale=0.05, size=xs.shape)
    problem.calc_diff(data, xs_gap, us)
    d_fddp = dense.ddp_step(problem, xs_gap, us)
    d_newton_gap = dense.newton_step(problem, xs_gap, us)
    d_kkt_gap = kkt_step(data, gaps=True)
    out["gaps"] = {"max_gap": float(np.abs(data.fs).max()), "max_abs_dU": float(np.abs(d_newton_gap).max()),
                   "fddp_vs_newton": float(np.abs(d_fddp - d_newton_gap).max()),
                   "fddp_vs_kkt": float(np.abs(d_fddp - d_kkt_gap).max())}
    # along the Gauss-Newton DDP iterates: how far second-order DDP and Gauss-Newton are from Newton
    table = []
    for k in table_iters:
        xs, us = iterate(k)
        row = exact_newton(problem, data, xs, us)
        row.update(iteration=k, cost=float(data.cost.sum()))
        table.append(row)
    out["along_iterates"] = table
    return out


def iteration_counts(T: int = 10, max_iter: int = 200) -> dict:
    """DDP (Gauss-Newton), DDP (second order) and FDDP on the task from the default guess."""
    task = talos_task(T)
    out = {}
    for label, name, kw in (("ddp_gauss_newton", "ddp", {}), ("ddp_second_order", "ddp", {"second_order": True}),
                            ("fddp", "fddp", {})):
        problem = task.build_problem()
        r = pinddp.SOLVERS[name](problem, max_iter=max_iter, **kw).solve()
        out[label] = {"iterations": r.iterations, "converged": r.converged, "cost": r.cost,
                      "stop": r.stop, "solve_time_s": r.solve_time_s}
    return out


def report_text(steps: dict, iters: dict) -> str:
    gn, ex, gp = steps["gauss_newton"], steps["exact_newton"], steps["gaps"]
    lines = [
        f"talos_arm, T = {steps['T']} (nu = {steps['nu']}, ndx = {steps['ndx']}), linearized at the iterate after "
        f"{steps['point_iters']} Gauss-Newton DDP iterations (cost {steps['cost_at_point']:.6g}); regularization 0",
        "  max |dU_riccati - dU_dense| [N m]:",
        f"  {'1. Gauss-Newton DDP vs dense Newton step (stacked controls)':<62}{gn['ddp_vs_newton']:.2e}  "
        f"(|dU| up to {gn['max_abs_dU']:.3g}; vs the KKT system with states {gn['ddp_vs_kkt']:.2e})",
        f"  {'2. FDDP vs dense Newton step, gaps up to %.2g' % gp['max_gap']:<62}{gp['fddp_vs_newton']:.2e}  "
        f"(|dU| up to {gp['max_abs_dU']:.3g}; vs the KKT system with states {gp['fddp_vs_kkt']:.2e})",
        f"  {'3. Riccati with costates vs dense exact Newton on J(U)':<62}{ex['riccati_with_costates_vs_dense']:.2e}  "
        f"(|dU| up to {ex['max_abs_dU']:.3g}, Hessian min eigenvalue {ex['hessian_min_eig']:.2e})",
        "  along the Gauss-Newton DDP iterates, distance to the exact Newton step dU_N (Vx != lam off the optimum):",
        f"  {'iter':>6} {'cost':>14} {'max|dU_N|':>10} {'2nd-order DDP':>14} {'Gauss-Newton':>13}",
    ]
    for r in steps["along_iterates"]:
        lines.append(f"  {r['iteration']:>6} {r['cost']:>14.10g} {r['max_abs_dU']:>10.2e} "
                     f"{r['second_order_ddp_vs_dense']:>14.2e} {r['gauss_newton_vs_dense']:>13.2e}")
    lines.append(f"iterations from the default guess (T = {steps['T']}, th_stop 1e-9):")
    for label, r in iters.items():
        lines.append(f"  {label:<18} {r['iterations']:4d} iterations  converged {str(r['converged']):<5}  "
                     f"cost {r['cost']:.10g}")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    # the whole summary paragraph, not its first line
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    p.add_argument("--T", type=int, default=10, help="horizon (default 10; the dense systems grow like T^2)")
    p.add_argument("--point-iters", type=int, default=2,
                   help="linearize at the iterate after this many Gauss-Newton DDP iterations (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the state perturbation that makes the gaps")
    p.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    p.add_argument("--quiet", action="store_true", help="do not print the figures")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if not 1 <= args.T <= 200:
        print(f"ddp_is_newton: --T must be in [1, 200] (dense algebra), got {args.T}", file=sys.stderr)
        return 2
    try:
        steps = compare_steps(args.T, args.seed, args.point_iters)
        iters = iteration_counts(args.T)
    except pinddp.PinddpError as exc:
        print(f"ddp_is_newton: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(report_text(steps, iters))
    if args.json:
        path = pathlib.Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps({"steps": steps, "iterations": iters}, indent=1))
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING)
    sys.exit(main())
