"""Margins of the linearised loop (hyswarm.deployment.linear / .margins / .checks).

The done-when of issue 15: on a 12-agent complete graph with (17), a control_period or an
actuation_delay 10% above the reported bound makes the loop leave its equilibrium (the
simulated state grows) and the check fail; 10% below, it settles back and the check passes.
The communication-delay margin of this loop is infinite (no crossing frequency), and the
simulation with a long delay settles.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

import hyswarm
from hyswarm import moments
from hyswarm.config import config_from_dict
from hyswarm.deployment import Deployment, linear
from hyswarm.deployment import margins as mg
from hyswarm.deployment.checks import margin_checks, saturation_region

TXT = """
name = "dep12"
[swarm]
n = 12
initial = { kind = "random", box = [-3.0, 3.0], seed = 2, min_separation = 0.5 }
[network]
topology = "complete"
[estimator]
kind = "pi"
[gains]
B = 2.0
Gamma = [4.0, 4.0, 1.0, 1.0, 1.0]
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [1.0, 0.5], a1 = 2.0, a2 = 1.0, theta = 0.3 }]
[sim]
t_end = 20.0
max_step = 0.002
"""


@pytest.fixture(scope="module")
def cfg():
    return config_from_dict(tomllib.loads(TXT))


@pytest.fixture(scope="module")
def lin(cfg):
    return linear.linearise(cfg)


@pytest.fixture(scope="module")
def rows(cfg):
    return {c.id: c for c in margin_checks(cfg)}


def _with(cfg, **kw):
    return dataclasses.replace(cfg, deployment=Deployment(**kw))


# ----------------------------------------------------------------------------- the model


def test_target_configuration_has_the_target_moments(cfg):
    p = linear.target_configuration(cfg)
    np.testing.assert_allclose(
        moments.swarm_moments(p), cfg.reference.waypoints[-1].f, rtol=1e-12, atol=1e-12
    )


def _full_jacobian(cfg, p_eq, h=1e-6):
    """Central differences of the nonlinear (v, x) right-hand side of (16)+(17) at the target."""
    from hyswarm import controller

    n = cfg.n
    g = cfg.gains
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    L = np.asarray(linear.linearise(cfg, p_eq).laplacian_kron())

    def rhs(z):
        # z = (dp, dv, dx): positions enter through J(p) in (16) and the x-dynamics
        p = p_eq + z[: 2 * n].reshape(n, 2)
        v = z[2 * n : 4 * n].reshape(n, 2)
        x = fs + z[4 * n :].reshape(n, 5)
        a = controller.control_law(p, v, x, fs, g.B, g.Gamma, g.Delta)
        xd = np.einsum("nkj,nj->nk", moments.dphi(p), v).ravel() - L @ (x - fs).ravel()
        return np.concatenate([v.ravel(), a.ravel(), xd])

    N = 9 * n
    Jm = np.zeros((N, N))
    for k in range(N):
        e = np.zeros(N)
        e[k] = h
        Jm[:, k] = (rhs(e) - rhs(-e)) / (2 * h)
    return Jm


def test_reduced_linearisation_is_the_jacobian_of_the_nonlinear_loop(cfg, lin):
    n = cfg.n
    Jm = _full_jacobian(cfg, lin.p_eq)
    # positions do not feed back at the target: their columns vanish outside dp' = v
    np.testing.assert_allclose(Jm[2 * n :, : 2 * n], 0.0, atol=1e-6)
    np.testing.assert_allclose(Jm[2 * n :, 2 * n :], lin.continuous(), rtol=1e-6, atol=1e-6)


def test_per_mode_model_matches_the_full_linearisation_for_a_homogeneous_swarm(lin):
    """Every agent with the same J and gains: the spectrum is the union of the 7-state modes."""
    n = lin.n
    J = np.broadcast_to(lin.J[0], lin.J.shape).copy()
    Kv = np.broadcast_to(lin.Kv[0], lin.Kv.shape).copy()
    Kx = np.broadcast_to(lin.Kx[0], lin.Kx.shape).copy()
    hom = dataclasses.replace(lin, J=J, Kv=Kv, Kx=Kx)
    full = np.sort_complex(np.linalg.eigvals(hom.continuous()))
    per = np.concatenate([np.linalg.eigvals(linear.mode_matrix(Kv[0], Kx[0], J[0], lam))
                          for lam in lin.lam])  # fmt: skip
    assert per.size == full.size == 7 * n
    d = np.abs(full[:, None] - per[None, :]).min(axis=1)
    assert d.max() < 1e-8 * np.abs(full).max()


def test_per_mode_model_does_not_describe_a_real_formation(lin):
    """Distinct positions couple the modes: using agent 0's J for all is visibly wrong."""
    full = np.linalg.eigvals(lin.continuous())
    per = np.concatenate([np.linalg.eigvals(linear.mode_matrix(lin.Kv[0], lin.Kx[0], lin.J[0], lam))
                          for lam in lin.lam])  # fmt: skip
    d = np.abs(full[:, None] - per[None, :]).min(axis=1)
    assert d.max() > 1e-2 * np.abs(full).max()


def test_sampled_matrix_tends_to_the_continuous_loop(lin):
    A = lin.continuous()
    for T in (1e-3, 1e-4):
        Phi = linear.sampled_matrix(lin, T)
        np.testing.assert_allclose((Phi - np.eye(A.shape[0])) / T, A, atol=5 * T * np.abs(A).max() ** 2)


# ----------------------------------------------------------------------------- margins


def test_actuation_margin_agrees_with_an_independent_discretisation(lin):
    """The crossing-frequency margin against the one-period map with a small period
    (a discretisation of the delay equation, no frequency analysis)."""
    m = mg.actuation_delay_margin(lin)
    assert math.isfinite(m.bound) and m.omega is not None
    # at the crossing the phase condition holds: e^{-i w tau} mu = 1
    G = lin.actuation_loop(np.array([m.omega]))[0]
    mu = np.linalg.eigvals(G)
    assert np.min(np.abs(np.exp(-1j * m.omega * m.bound) * mu - 1.0)) < 1e-6
    for f, inside in ((0.9, True), (1.1, False)):
        rho = mg.spectral_radius(linear.sampled_matrix(lin, 0.005, act_delay=f * m.bound))
        assert (rho < 1.0) is inside, (f, rho)


def test_comm_margin_is_infinite_here_and_the_magnitude_condition_has_no_root(lin):
    m = mg.comm_delay_margin(lin)
    assert math.isinf(m.bound) and not m.crossings and m.evidence == "exact"
    assert m.data["corroboration_max"] <= 1.0
    # above omega_max the norm bound proves |G| < 1; below it, the theorem: spot-check the loop
    w = np.geomspace(1e-3, m.omega_max, 50)
    rho = np.abs(np.linalg.eigvals(lin.comm_loop(w))).max(axis=1)
    assert np.all(rho < 1.0)
    G = lin.comm_loop(np.array([m.omega_max * 1.0001, 10 * m.omega_max]))
    assert np.all(np.linalg.norm(G, 2, axis=(1, 2)) < 1.0)


def test_coarse_crossing_scan_agrees_with_a_dense_one(lin):
    """The default scan (16 points a decade, refined near 1) against 400 points a decade."""
    coarse = mg.actuation_delay_margin(lin)
    dense = mg.actuation_delay_margin(lin, per_decade=400)
    assert coarse.bound == pytest.approx(dense.bound, rel=1e-9)
    assert coarse.omega == pytest.approx(dense.omega, rel=1e-9)
    # every crossing of the dense scan is found by the coarse one (same frequencies)
    # (the ones that cannot hold the smallest delay are reported with their bracket)
    assert len(coarse.crossings) == len(dense.crossings)
    for c, d in zip(coarse.crossings, dense.crossings, strict=True):
        if c["refined"] and d["refined"]:
            assert c["omega"] == pytest.approx(d["omega"], rel=1e-9)
        elif not c["refined"]:
            assert c["omega_lo"] <= d["omega"] <= c["omega_hi"]
            assert c["tau_lo"] <= d["tau"]
    assert coarse.data["evaluations"] < 0.2 * dense.data["evaluations"]


def test_period_scan_with_a_coarse_ratio_agrees_with_a_fine_one(lin):
    a = mg.sample_period_margin(lin)
    b = mg.sample_period_margin(lin, ratio=1.01)
    assert a.bound == pytest.approx(b.bound, rel=2e-6)
    assert a.scanned < 0.25 * b.scanned


def _dip_loop(w0, depth, width):
    """A 2x2 loop whose first eigenvalue's modulus dips below 1 only on ``|log(w/w0)| < width``
    (and otherwise stays at ``1 + depth``); the second eigenvalue has modulus 1/w."""

    def loop(omega):
        u = np.log(np.asarray(omega) / w0)
        m1 = np.exp(depth * (1.0 - 2.0 * np.exp(-((u / width) ** 2) * np.log(2.0))))
        G = np.zeros((len(u), 2, 2), dtype=complex)
        G[:, 0, 0] = m1 * np.exp(0.5j)
        G[:, 1, 1] = np.exp(0.3j) / np.asarray(omega)
        return G

    return loop


def test_a_dip_through_one_between_grid_points_is_found_by_subdivision(monkeypatch):
    # a dip (half-width 0.4 grid steps) centred between two grid points: both see the
    # modulus approach 1 (log-modulus 0.016, 0.05 one step further), neither sees it below
    step = math.log(10.0) / mg.PER_DECADE
    w0 = 1e-3 * 10.0 ** (40.5 / mg.PER_DECADE)
    loop = _dip_loop(w0, 0.05, 0.4 * step)
    cr, data = mg._unit_crossings(loop, 1e-3, 1e3)
    dip = [c for c in cr if abs(math.log(c["omega"] / w0)) < step]
    assert len(dip) == 2 and data["subdivided"] >= 1  # in and out
    for c in dip:
        assert c["modulus"] == pytest.approx(1.0, abs=1e-9)
    # just beyond: without subdivision the coarse grid misses it
    monkeypatch.setattr(mg, "NEAR_DEPTH", 0)
    cr0, _ = mg._unit_crossings(loop, 1e-3, 1e3)
    assert not [c for c in cr0 if abs(math.log(c["omega"] / w0)) < step]


def test_a_dip_is_found_while_another_mode_hovers_closer_to_one():
    """Found by review: the subdivision looked only at the modulus closest to 1 at each grid
    point; a second mode hovering just outside the circle (log-modulus 0.01, never crossing)
    hid the dip of the first, whose crossing holds the smallest delay (1.5 s, against 3 s)."""
    step = math.log(10.0) / mg.PER_DECADE
    w0 = 1e-3 * 10.0 ** (40.5 / mg.PER_DECADE)
    dip = _dip_loop(w0, 0.05, 0.4 * step)

    def loop(omega):
        G2 = dip(omega)
        G = np.zeros((len(G2), 3, 3), dtype=complex)
        G[:, 0, 0] = G2[:, 0, 0]
        G[:, 1, 1] = np.exp(3.0j) / np.asarray(omega)  # crossing at w = 1: tau = 3 s
        G[:, 2, 2] = math.exp(0.01) * np.exp(2.0j)  # hovering near 1, always outside
        return G

    cr, _ = mg._unit_crossings(loop, 1e-3, 1e3)
    dense, _ = mg._unit_crossings(loop, 1e-3, 1e3, per_decade=400)
    assert len([c for c in dense if abs(math.log(c["omega"] / w0)) < step]) == 2  # the dip is real
    found = [c for c in cr if abs(math.log(c["omega"] / w0)) < step]
    assert len(found) == 2
    assert min(c["tau"] for c in cr) == pytest.approx(min(c["tau"] for c in dense), rel=1e-9)
    assert min(c["tau"] for c in cr) < 2.0  # the dip's 0.5 rad / ~0.32 rad/s, not the 3 s crossing


def test_comm_margin_without_the_theorems_premise_is_scanned_not_proved():
    """Damping with an indefinite symmetric part: the bound exceeds 1, the loop is scanned."""
    from .test_deployment_audit import _random_lin

    m = mg.comm_delay_margin(_random_lin(0, "path", bad=True))
    assert m.evidence == "sampled" and m.data["corroboration_failed"]
    assert m.data["corroboration_max"] > 1.0 and math.isfinite(m.bound)


def test_comm_theorem_bound_bounds_the_loop_and_is_below_one(lin):
    w = np.geomspace(1e-3, 1e3, 200)
    rho = np.abs(np.linalg.eigvals(lin.comm_loop(w))).max(axis=1)
    b = mg.comm_theorem_bound(lin, w)
    assert np.all(rho <= b * (1 + 1e-12)) and np.all(b < 1.0)


def test_period_bound_brackets_the_loss_of_stability(lin):
    pm = mg.sample_period_margin(lin)
    assert pm.rho_lo < 1.0 <= pm.rho_hi
    assert pm.hi - pm.lo <= 2e-6 * pm.hi
    assert mg.spectral_radius(linear.sampled_matrix(lin, 0.9 * pm.bound)) < 1.0
    assert mg.spectral_radius(linear.sampled_matrix(lin, 1.1 * pm.bound)) > 1.0


# ----------------------------------------------------------------------------- done-when


def _perturbed_run(cfg, p_eq, dep, *, t_end, eps=1e-4, mode=None, max_step=None):
    """Nonlinear deployment simulation from the equilibrium plus the least stable mode."""
    lin = linear.linearise(cfg, p_eq)
    if dep.control_period > 0:
        M = linear.sampled_matrix(lin, dep.control_period)
    else:
        M = lin.continuous()
    w, V = np.linalg.eig(M)
    k = int(np.argmax(np.abs(w) if dep.control_period > 0 else w.real))
    vec = np.real(V[: 7 * cfg.n, k] if mode is None else mode)
    vec = vec / np.abs(vec).max()
    n = cfg.n
    dv = vec[: 2 * n].reshape(n, 2)
    dx = vec[2 * n : 7 * n].reshape(n, 5)
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    raw = dict(cfg.raw)
    raw["swarm"] = {"n": n, "initial": {"kind": "explicit", "positions": p_eq.tolist(),
                                         "velocities": (eps * dv).tolist()}}  # fmt: skip
    raw["estimator"] = {"kind": "pi", "w0": (fs - moments.phi(p_eq) + eps * dx).tolist()}
    raw["deployment"] = {k: v for k, v in dep.to_dict().items() if k != "accel_max"}
    c = config_from_dict(raw)
    tr = hyswarm.simulate(c, t_end=t_end, max_step=max_step, check_halving=False)
    dev = np.abs(tr.v).reshape(len(tr.t), -1).max(axis=1)
    return tr, dev


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_sample_period_margin_agrees_with_simulation(cfg, rows, factor):
    row = rows["deployment.sample_period"]
    bound = row.data["bound"]
    at = next(e for e in margin_checks(cfg)[0].data["equilibria"] if e["at"] == row.data["at"])
    dep = Deployment(control_period=factor * bound)
    tr, dev = _perturbed_run(cfg, np.array(at["p_eq"]), dep, t_end=30.0)
    grown = dev[-1] / dev[0]
    st = {c.id: c for c in margin_checks(_with(cfg, control_period=factor * bound))}
    if factor < 1:
        assert grown < 1e-2 and st["deployment.sample_period"].status == "pass"
    else:
        assert grown > 1e2 and st["deployment.sample_period"].status == "fail"
        assert st["deployment.sample_period"].margin < 0


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_actuation_delay_margin_agrees_with_simulation(cfg, rows, factor):
    row = rows["deployment.actuation_delay"]
    bound = row.data["bound"]
    at = next(e for e in margin_checks(cfg)[0].data["equilibria"] if e["at"] == row.data["at"])
    dep = Deployment(actuation_delay=factor * bound)
    # the delayed command is read from the dense output (no hold): max_step 0.01 is exact
    # enough (fourth order; RK4 stable, fastest rate ~13 1/s) and 5x cheaper than 0.002
    tr, dev = _perturbed_run(cfg, np.array(at["p_eq"]), dep, t_end=25.0, max_step=0.01)
    grown = dev[-1] / np.max(dev[: len(dev) // 10])
    status = {c.id: c.status for c in margin_checks(_with(cfg, actuation_delay=factor * bound))}
    if factor < 1:
        assert grown < 1e-1 and status["deployment.actuation_delay"] == "pass"
    else:
        assert grown > 10 and status["deployment.actuation_delay"] == "fail"


def test_long_comm_delay_settles_where_the_margin_is_infinite(cfg, rows):
    row = rows["deployment.comm_delay"]
    assert row.data["infinite"] and row.margin is None
    assert "stable for every constant delay" in row.detail
    at = next(e for e in margin_checks(cfg)[0].data["equilibria"] if e["at"] == row.data["at"])
    tr, dev = _perturbed_run(cfg, np.array(at["p_eq"]), Deployment(comm_delay=(1.0, 1.0)),
                             t_end=30.0, eps=1e-3, max_step=0.01)  # fmt: skip
    third = len(dev) // 3
    assert dev[-1] < 0.2 * dev.max() and dev[-1] < 0.7 * dev[2 * third]  # decays, no growth
    status = {c.id: c.status for c in margin_checks(_with(cfg, comm_delay=(1.0, 1.0)))}
    assert status["deployment.comm_delay"] == "pass"


def test_rows_without_deployment_are_info_and_name_their_bound(rows):
    for cid in ("deployment.sample_period", "deployment.actuation_delay", "deployment.comm_delay"):
        assert rows[cid].status == "info"
        assert rows[cid].evidence == ("exact" if cid.endswith("comm_delay") else "sampled")
        assert "bound" in rows[cid].data
    assert rows["deployment.sample_period"].margin == pytest.approx(rows["deployment.sample_period"].data["bound"])


def test_value_at_the_bound_is_inconclusive(cfg, rows):
    bound = rows["deployment.sample_period"].data["bound"]
    st = {c.id: c.status for c in margin_checks(_with(cfg, control_period=bound))}
    assert st["deployment.sample_period"] == "inconclusive"


# ----------------------------------------------------------------------------- saturation


def test_saturation_region_bounds_the_command(cfg):
    """Sample states on the level set's bounding box and check |u_i| <= accel_max."""
    from hyswarm import controller

    reg = saturation_region(cfg, 4.0)
    assert reg["u_bound"] <= 4.0 * (1 + 1e-9)
    c = reg["c"]
    rng = np.random.default_rng(0)
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    p_eq = linear.target_configuration(cfg)
    worst = 0.0
    for _ in range(200):
        v = rng.normal(size=(cfg.n, 2))
        v *= math.sqrt(c) / np.linalg.norm(v) * rng.uniform(0, 1)
        e = rng.normal(size=(cfg.n, 5))
        e *= math.sqrt(c / 2.0) / np.linalg.norm(e) * rng.uniform(0, 1)
        x = moments.swarm_moments(p_eq) + e
        u = controller.control_law(p_eq, v, x, fs, cfg.gains.B, cfg.gains.Gamma)
        worst = max(worst, float(np.max(np.hypot(u[:, 0], u[:, 1]))))
    assert worst <= 4.0
    # the bound is increasing in c: just beyond the region it exceeds the limit
    assert saturation_region(cfg, 4.0 * 1.5)["c"] > c


def test_saturation_row(cfg):
    st = {c.id: c for c in margin_checks(_with(cfg, accel_max=4.0))}["deployment.saturation"]
    assert st.status in ("info", "pass")
    assert "m/s" in st.detail and " m" in st.detail
    inf_row = {c.id: c for c in margin_checks(cfg)}["deployment.saturation"]
    assert inf_row.status == "info" and "inf" in inf_row.detail


def _sat_cfg(**extra):
    P = np.array([[0.0, 0.0], [2.0, 0.3], [0.2, 2.0], [2.2, 2.1]])
    V = np.zeros((4, 2))
    V[0] = [0.1, 0.0]  # towards the obstacle below
    f = moments.swarm_moments(P)
    raw = {"name": "sat",
           "swarm": {"n": 4, "initial": {"kind": "explicit", "positions": P.tolist(),
                                         "velocities": V.tolist()}},
           "network": {"topology": "complete"},
           "estimator": {"kind": "pi", "gamma": 0.0, "w0": (f - moments.phi(P)).tolist()},
           "gains": {"B": 2.0, "Delta": 0.0, "Gamma": 2.0, "nu": 1.0},
           "reference": {"waypoints": [{"t": 0.0, "f": f.tolist()}]},
           "sim": {"t_end": 0.5, "max_step": 0.002}, **extra}  # fmt: skip
    return raw


AVOID = {"r_s": 0.5, "alpha_s_deg": 60.0, "k_gyro": 20.0, "k_brake": 5.0, "safety_radius": 0.02,
         "obstacles": [{"kind": "circle", "center": [0.3, 0.0], "radius": 0.1}]}


def test_saturation_is_not_passed_when_avoidance_adds_to_the_command():
    """Found by review: Psi(0) = 0.01 <= c = 0.082 passed 'the limit is never reached' with
    avoidance configured, but the level set bounds law (16) only: the ideal loop's command
    reaches 10 m/s^2 turning at the obstacle (accel_max = 4)."""
    dep = {"accel_max": 4.0}
    cfg = config_from_dict(_sat_cfg(avoidance=AVOID, deployment=dep))
    row = {c.id: c for c in margin_checks(cfg, psi_decreases=True)}  # Gamma = (1 + nu) I
    sat = row["deployment.saturation"]
    ideal = hyswarm.simulate(config_from_dict(_sat_cfg(avoidance=AVOID)), check_halving=False)
    acc = np.linalg.norm(np.diff(ideal.v, axis=0) / np.diff(ideal.t)[:, None, None], axis=-1)
    assert acc.max() > 2.0 * 4.0  # the limit is reached
    assert sat.status == "info" and "avoidance" in sat.detail
    # the boundary: without avoidance the same start passes; sampled, it is not proved
    ok = {c.id: c for c in margin_checks(config_from_dict(_sat_cfg(deployment=dep)),
                                         psi_decreases=True)}  # fmt: skip
    assert ok["deployment.saturation"].status == "pass"
    sampled = config_from_dict(_sat_cfg(deployment={**dep, "control_period": 0.01}))
    rows = {c.id: c for c in margin_checks(sampled, psi_decreases=True)}
    assert rows["deployment.saturation"].status == "info"


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_sampled_actuation_delay_margin_agrees_with_simulation(cfg, factor):
    """With control_period > 0 the delay margin is that of the one-period map with the
    delayed commands held in registers; the nonlinear sampled simulation agrees."""
    T = 0.05
    rows = {c.id: c for c in margin_checks(_with(cfg, control_period=T))}
    row = rows["deployment.actuation_delay"]
    bound = row.data["bound"]
    assert 0 < bound < math.inf and not row.data.get("lower_bound_only")
    at = next(e for e in rows["deployment.linearisation"].data["equilibria"] if e["at"] == row.data["at"])
    tr, dev = _perturbed_run(cfg, np.array(at["p_eq"]),
                             Deployment(control_period=T, actuation_delay=factor * bound), t_end=40.0)  # fmt: skip
    status = {c.id: c.status for c in margin_checks(_with(cfg, control_period=T,
                                                          actuation_delay=factor * bound))}  # fmt: skip
    if factor < 1:
        assert dev[-1] < 0.1 * dev.max() and status["deployment.actuation_delay"] == "pass"
    else:
        assert dev[-1] > 10 * dev[0] and status["deployment.actuation_delay"] == "fail"



# ----------------------------------------------------------------------------- no silent gaps


def _complete(n, extra=""):
    return config_from_dict(tomllib.loads(TXT.replace("n = 12", f"n = {n}").replace(
        "box = [-3.0, 3.0]", "box = [-5.0, 5.0]") + extra))  # fmt: skip


def test_margins_above_40_agents_are_computed_at_one_equilibrium():
    rows = {c.id: c for c in margin_checks(_complete(44))}
    lin = rows["deployment.linearisation"]
    assert len(lin.data["equilibria"]) == 1 and "one equilibrium only" in lin.detail
    for cid in ("deployment.sample_period", "deployment.actuation_delay"):
        assert math.isfinite(rows[cid].data["bound"]) and rows[cid].data["bound"] > 0


def test_margins_above_80_agents_are_inconclusive_with_the_reason():
    cfg = _complete(81, "[deployment]\ncontrol_period = 0.01\n")
    rows = {c.id: c for c in margin_checks(cfg)}
    assert "n = 81 > 80" in rows["deployment.linearisation"].detail
    assert rows["deployment.sample_period"].status == "inconclusive"
    assert "n = 81 > 80" in rows["deployment.sample_period"].detail
    assert rows["deployment.actuation_delay"].status == "info"  # value 0: nothing to bound


def test_ramp_estimator_margins_say_why():
    """(14): the actuation-delay margin is derived (tests/test_deployment_quasi.py checks it
    against simulation); a sampled or delayed (14) is not defined, and the rows say so."""
    cfg = config_from_dict(tomllib.loads(TXT.replace('kind = "pi"', 'kind = "ramp"\nalpha = 1.0')))
    rows = {c.id: c for c in margin_checks(cfg)}
    assert "(v, x, x')" in rows["deployment.linearisation"].detail
    assert math.isfinite(rows["deployment.actuation_delay"].data["bound"])
    for key in ("deployment.sample_period", "deployment.comm_delay"):
        assert rows[key].status == "info" and "not defined" in rows[key].detail


def test_gamma_margins_are_derived_now():
    """Was 'not derived' (and any value inconclusive); tests/test_deployment_gamma.py checks
    the numbers against simulation."""
    cfg = config_from_dict(tomllib.loads(TXT.replace('kind = "pi"', 'kind = "pi"\ngamma = 0.5')))
    rows = {c.id: c for c in margin_checks(_with(cfg, control_period=0.01))}
    assert "biased equilibrium" in rows["deployment.linearisation"].detail
    assert rows["deployment.sample_period"].status == "pass"


SAT = """
name = "sat12"
[swarm]
n = 12
initial = { kind = "random", box = [-3.0, 3.0], seed = 2, min_separation = 0.5 }
[network]
topology = "complete"
[estimator]
kind = "pi"
[gains]
B = 2.0
Gamma = 2.0
nu = 1.0
[reference]
waypoints = [{ t = 0.0, mu = [1.0, 0.5], a1 = 2.0, a2 = 1.0, theta = 0.3 }]
[sim]
t_end = 6.0
max_step = 0.005
"""


def _start_on_level(cfg, psi0, seed=0):
    """A start at the target configuration, estimates exact, velocities with Psi(0) = psi0."""
    p = linear.target_configuration(cfg)
    fs = np.asarray(cfg.reference.waypoints[-1].f)
    v = np.random.default_rng(seed).normal(size=(cfg.n, 2))
    v *= math.sqrt(psi0) / np.linalg.norm(v)
    raw = dict(cfg.raw)
    raw["swarm"] = {"n": cfg.n, "initial": {"kind": "explicit", "positions": p.tolist(),
                                             "velocities": v.tolist()}}  # fmt: skip
    raw["estimator"] = {"kind": "pi", "w0": (fs - moments.phi(p)).tolist()}
    return raw


@pytest.mark.parametrize("inside", [True, False])
def test_a_start_inside_the_saturation_region_never_saturates(inside):
    """Psi(0) = 0.9 c: the run with accel_max is the unsaturated run, bit for bit (the limit
    never binds); 1000 c: it binds (still conservative: this start first saturates between 200 c and 400 c)."""
    cfg = config_from_dict(tomllib.loads(SAT))
    amax = 4.0
    reg = saturation_region(cfg, amax)
    raw = _start_on_level(cfg, (0.9 if inside else 1000.0) * reg["c"])
    runs = []
    for a in (amax, 1e6):  # the same held-command loop, with and without a binding limit
        raw["deployment"] = {"accel_max": a}
        c = config_from_dict(raw)
        runs.append(hyswarm.simulate(c, check_halving=False))
    psi = runs[1].psi
    assert psi[0] == pytest.approx((0.9 if inside else 1000.0) * reg["c"], rel=1e-9)
    same = np.array_equal(runs[0].p, runs[1].p) and np.array_equal(runs[0].v, runs[1].v)
    if inside:
        assert same and np.max(psi) <= reg["c"]
    else:
        assert not same


def test_comm_frequency_bound_never_hangs_on_a_non_finite_norm(monkeypatch):
    """A nan gain norm made `while not ok(w)` loop forever; now it is a ValueError."""
    from hyswarm.deployment import margins

    class _Lin:
        gamma = 1.0

    monkeypatch.setattr(margins, "_norms", lambda lin: (1.0, float("nan"), 1.0, 1.0))
    monkeypatch.setattr(margins, "_h_norm", lambda lin: 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        margins._omega_bound_comm(_Lin())
    monkeypatch.setattr(margins, "_norms", lambda lin: (1.0, 1.0, 1.0, 1.0))
    w = margins._omega_bound_comm(_Lin())
    assert math.isfinite(w) and w > 0
