"""Each closed form assembled once (analytic/_assembly.py), for numpy and for CasADi SX.

The same assembly evaluated with floats (the numpy closed forms, the reference) and as an SX
function (what the compiled closed form is made of) gives the same branches: configurations,
existence, singular bits, labels and the per-branch diagnostics (why a branch has no
solution, and where). The compiled closed form outputs those diagnostics; the unreachable
results of ``optik.solve`` / ``solve_all`` take their message and best effort from them, and
both equal what the numpy closed form says.
"""

import math

import casadi as ca
import numpy as np
import pytest

import optik
from optik import robots
from optik.solvers.analytic import analytic_solve, closed_form
from optik.solvers.analytic._assembly import ASSEMBLIES, WHY_INNER, WHY_OUTER, WHY_SHOULDER
from optik.solvers.analytic.structure import match
from optik.spatial._generic import CA, NP

NAMES = ("planar2r", "rrp_polar", "elbow_offset", "puma560", "ur5", "ur10", "rexarm4")


@pytest.fixture(scope="module")
def bots():
    return {n: robots.load(n) for n in NAMES}


def _frame0(table, T):
    """The target in DH frame 0, tool removed (as the numpy closed form brings it there)."""
    if table.base_inv is not None:
        T = table.base_inv @ T
    if table.tool is not None:
        T = T @ np.linalg.inv(table.tool)
    return T


def _targets(robot, rng):
    Q = robot.random_configurations(10, rng=rng)
    if robot.dof == 6:
        Q[0, 4] = 0.0
        Q[1, 4] = math.pi
        Q[2, 2] = 0.0
    else:
        Q[0, -1] = 0.0
    Ts = [robot.fk(q) for q in Q]
    for k, s in ((3, 1.7), (4, 0.02), (5, 3.0)):  # beyond reach, near the base, far away
        Ts[k] = Ts[k].copy()
        Ts[k][:3, 3] *= s
    return Ts


def _sx_function(name, table, n_x, dof):
    x = ca.SX.sym("x", n_x)
    free = ca.SX.sym("free", dof)
    tol, phi = ca.SX.sym("tol"), ca.SX.sym("phi")
    target = CA.mat_entries(ca.reshape(x, 4, 4).T) if n_x == 16 else [x[i] for i in range(3)]
    branches = ASSEMBLIES[name](CA, table, target, [free[j] for j in range(dof)], tol, phi)
    rows = []
    for b in branches:
        rows.append(ca.vertcat(*b.q, b.ok, b.exists, b.why, b.at[0], b.at[1], b.bits,
                               *[sel for sel, _ in b.parts]))
    return ca.Function("assembly", [x, free, tol, phi], [ca.horzcat(*rows).T]), branches


@pytest.mark.parametrize("name", NAMES)
def test_numpy_and_sx_assemblies_give_the_same_branches(bots, name):
    robot = bots[name]
    st, table = match(robot)
    n_x = 16 if st.pose else 3
    f, sx_branches = _sx_function(st.name, table, n_x, robot.dof)
    rng = np.random.default_rng(8)
    phi = 0.3 if st.target == "pitch" else 0.0
    tol = 1e-12 * max(1.0, table.size)
    checked = {"why": set(), "exists0": 0}
    for T in _targets(robot, rng):
        T0 = _frame0(table, T)
        target = T0.tolist() if st.pose else T0[:3, 3].tolist()
        free = rng.uniform(-1, 1, robot.dof).tolist()
        num = ASSEMBLIES[st.name](NP, table, target, free, tol, phi)
        x = T0.reshape(16) if st.pose else T0[:3, 3]
        sym = np.asarray(f(x, free, tol, phi))
        assert len(num) == len(sx_branches) == sym.shape[0]
        for b, row in zip(num, sym, strict=True):
            dof = robot.dof
            q = np.array([float(v) for v in b.q])
            assert np.abs(q - row[:dof]).max() < 1e-12
            assert float(bool(b.ok)) == row[dof] and float(bool(b.exists)) == row[dof + 1]
            assert float(b.why) == row[dof + 2]
            assert abs(float(b.at[0]) - row[dof + 3]) < 1e-12
            assert abs(float(b.at[1]) - row[dof + 4]) < 1e-12
            assert float(b.bits) == row[dof + 5]
            assert [float(sel) for sel, _ in b.parts] == list(row[dof + 6:])
            checked["why"].add(int(b.why))
            checked["exists0"] += not b.exists
            if b.ok:  # a branch that exists reaches the target (FK of the robot itself)
                F = table.fk(q)
                if st.pose:
                    assert np.abs(F - T0).max() < 1e-9
                elif st.target == "planar":
                    assert np.abs(F[:2, 3] - T0[:2, 3]).max() < 1e-9
                else:
                    assert np.abs(F[:3, 3] - T0[:3, 3]).max() < 1e-9
                assert b.why == 0
    if name != "rrp_polar":  # every other structure has targets out of reach here
        assert checked["why"] - {0}


def _unreachable_targets(name, robot, rng):
    out = []
    for q in robot.random_configurations(12, rng=rng):
        T = robot.fk(q)
        T[:3, 3] *= rng.choice([1.6, 2.5, 0.03])
        out.append(T if robot.dof == 6 else (T[:2, 3] if name == "planar2r" else T[:3, 3]))
    return out


@pytest.mark.parametrize("name", ["planar2r", "elbow_offset", "puma560", "ur5", "ur10"])
def test_unreachable_results_come_from_the_compiled_diagnostics(bots, name):
    robot = bots[name]
    rng = np.random.default_rng(12)
    compiled = 0
    whys = set()
    for target in _unreachable_targets(name, robot, rng):
        ref = analytic_solve(robot, target)  # the numpy closed form: the reference
        sols = optik.solve_all(robot, target, method="analytic")
        one = optik.solve(robot, target, method="analytic", q0=np.zeros(robot.dof))
        if ref.reachable:
            assert sols and all(s.status == "converged" for s in sols)
            continue
        assert len(sols) == 1
        for r in (sols[0], one):
            assert r.status == "unreachable" and not r.success
            assert r.message == ref.message, (r.message, ref.message)
            d = np.asarray(r.q) - ref.best_effort
            d = np.where(robot.revolute, np.remainder(d + np.pi, 2 * np.pi) - np.pi, d)
            assert np.abs(d).max() < 1e-12
            compiled += r.info.get("compiled", False)
        cf = closed_form(robot)
        x = target if robot.dof == 6 else np.append(target, 0.0)[:3]
        _, info, best = cf.function(np.asarray(x, float), np.zeros(robot.dof),
                                    np.array([0.0, 1e-9, 0.0, 1e-9]))
        assert best[0] == -1 and np.all(info[:, 8] != 0)  # every branch says why
        whys |= set(info[:, 8].astype(int).tolist())
        assert np.all(info[:, 10] > 0)
    assert compiled >= 4
    assert whys <= {WHY_SHOULDER, WHY_OUTER, WHY_INNER} and WHY_OUTER in whys


def test_diagnostics_name_the_failing_sub_problem(bots):
    robot = bots["ur5"]
    cf = closed_form(robot)
    T = robot.fk(np.array([0.3, -1.0, 1.0, 0.2, 0.7, 0.1]))
    T[:3, 3] *= 3.0  # far beyond the elbow's reach
    _, info, best = cf.function(T, np.zeros(6), np.array([0.0, 1e-9, 0.0, 1e-9]))
    assert best[0] == -1
    why, dist, bound = info[:, 8], info[:, 9], info[:, 10]
    reach = abs(robot.model.meta["dh"]["a"][1]) + abs(robot.model.meta["dh"]["a"][2])
    assert np.all(why == WHY_OUTER) and np.allclose(bound, reach) and np.all(dist > reach)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.4]  # the wrist point at the base axis: closer than d4
    T[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    _, info, best = cf.function(T, np.zeros(6), np.array([0.0, 1e-9, 0.0, 1e-9]))
    assert best[0] == -1 and np.all(info[:, 8] == WHY_SHOULDER)
    assert np.allclose(info[:, 10], robot.model.meta["dh"]["d"][3])
    res = optik.solve(robot, T, method="analytic")
    assert res.info["compiled"] and "closer than the shoulder offset |d4|" in res.message
    assert res.message == analytic_solve(robot, T).message
