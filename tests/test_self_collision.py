"""Self-collision: the ACM's rules, the stored matrix, and agreement of the
analytic capsule clearances with MuJoCo's own collision detection."""

from __future__ import annotations

import copy
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from armjax import kinematics, mjcf
from armjax import self_collision as sc
from armjax.self_collision import generate
from armjax.cli import acm as acm_cli

STORED = mjcf.MJCF_DIR / "aubo_i5.acm.json"
# MuJoCo tolerance: a penetration deeper than this (m) on a checked pair must
# be a negative analytic clearance, and an analytic clearance below -TOL must
# be a MuJoCo contact of that pair
TOL = 1e-3
DIST_TOL = 1e-5  # |mj_geomDistance - analytic| (m)
N_CONFIGS = 2000

pytestmark = pytest.mark.xdist_group("self_collision")


@pytest.fixture(scope="module")
def arm():
    return mjcf.load_model("aubo_i5")


@pytest.fixture(scope="module")
def chain(arm):
    return kinematics.chain_from_model(arm)


@pytest.fixture(scope="module")
def fresh(arm):
    """A computation with the stored file's seed and sample count."""
    stored = json.loads(STORED.read_text())
    return generate.compute_acm(arm, samples=stored["samples"], seed=stored["seed"])


def test_stored_acm_is_a_fresh_computation(fresh):
    assert generate.to_json(fresh) == STORED.read_text()
    assert sc.load_acm(STORED) == fresh


def test_rules(fresh, chain):
    n = len(chain.capsule_body)
    assert fresh.names == ("shoulder_link", "upper_arm_link", "forearm_link", "wrist1_link",
                           "wrist2_link", "wrist3_link")
    for (i, j), reason, frac in zip(fresh.all_pairs, fresh.reasons, fresh.fractions):
        bi, bj = chain.capsule_body[i], chain.capsule_body[j]
        parent_child = chain.body_parent[bi] == bj or chain.body_parent[bj] == bi
        assert (reason == "adjacent") == parent_child, (i, j, reason)
        if reason == "always":
            assert frac >= fresh.always
        if reason == "checked":
            assert 0.0 < frac < fresh.always
        if reason == "never":
            assert frac == 0.0
    # a serial chain: n - 1 adjacent pairs; the wrist3 capsule overlaps wrist1's in every pose
    assert fresh.reasons.count("adjacent") == n - 1
    assert fresh.reason(3, 5) == "always" and fresh.reason(5, 3) == "always"
    assert fresh.pairs == ((0, 2), (0, 3), (0, 4), (0, 5), (1, 3), (1, 4), (1, 5), (2, 4), (2, 5))
    assert fresh.matrix() == ["-ACCCC", "A-ACCC", "CA-ACC", "CCA-AT", "CCCA-A", "CCCTA-"]
    assert 0.36 < fresh.self_colliding_fraction < 0.40  # the module docstring: 37.9 %


def test_never_needs_many_samples(arm):
    """With few samples no pair is skipped as 'never'; with the threshold lowered and
    contact taken far below overlap, pairs that never came that deep are."""
    small = generate.compute_acm(arm, samples=500, seed=3)
    assert "never" not in small.reasons
    assert small.reasons.count("adjacent") == 5
    deep = generate.compute_acm(arm, samples=500, seed=3, margin=-0.0999, never_min_samples=0)
    for reason, contacts, lowest in zip(deep.reasons, deep.contacts, deep.min_clearance):
        if reason == "never":
            assert contacts == 0 and lowest > generate.NEVER_CLEARANCE + deep.margin
    assert "never" in deep.reasons


def test_stored_acm_fits_the_scene_and_is_found(arm):
    scene = mjcf.load_model("scene_reach")
    acm = sc.load_acm(STORED)
    sc.check_acm(acm, scene)  # the scene holds the same arm
    assert sc.acm_path("aubo_i5") == STORED
    assert sc.acm_for("aubo_i5", arm) == acm


def test_stale_or_broken_acm_is_refused(arm, tmp_path):
    acm = sc.load_acm(STORED)
    spec = mujoco.MjSpec.from_file(str(mjcf.MJCF_DIR / "aubo_i5.xml"))
    spec.geom("forearm_link_capsule").size[0] = 0.05  # a fatter forearm: the ACM is stale
    with pytest.raises(ValueError, match="other link geometry"):
        sc.check_acm(acm, spec.compile())
    doc = json.loads(STORED.read_text())
    doc["pairs"][1]["reason"] = "never"
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="disagrees"):
        sc.load_acm(tmp_path / "bad.json")
    (tmp_path / "junk.json").write_text("{}")
    with pytest.raises(ValueError, match="format"):
        sc.load_acm(tmp_path / "junk.json")
    # no file beside a model: computed
    (tmp_path / "arm.xml").write_text((mjcf.MJCF_DIR / "aubo_i5.xml").read_text())
    got = sc.acm_for(tmp_path / "arm.xml", samples=300)
    assert got.samples == 300 and sc.acm_path(tmp_path / "arm.xml") == tmp_path / "arm.acm.json"


def test_hand_built_poses(chain):
    acm = sc.load_acm(STORED)
    clear = jax.jit(lambda q: sc.self_clearance(chain, acm, q))
    zero = jnp.zeros(6)
    home = jnp.asarray([0.0, 0.1, 1.6, -0.13, -1.5708, 0.0])
    folded = zero.at[2].set(3.0)  # forearm folded back onto the upper arm
    wrist_back = zero.at[3].set(2.5)  # wrist folded back onto the forearm
    assert float(clear(zero)) == pytest.approx(0.0175, abs=1e-6)  # forearm-wrist2, wrist straight
    assert float(clear(home)) > 0.0
    assert float(clear(folded)) < -0.02
    assert float(clear(wrist_back)) < -0.02
    # which pair: the forearm's end reaches the shoulder; wrist2 the forearm
    per = sc.pair_clearance(chain.capsules(folded), acm.pairs)
    assert float(per[acm.pairs.index((0, 2))]) < 0.0
    per = sc.pair_clearance(chain.capsules(wrist_back), acm.pairs)
    assert float(per[acm.pairs.index((2, 4))]) < 0.0
    # batched: vmap over poses equals the single calls, and leading axes work directly
    qs = jnp.stack([zero, home, folded, wrist_back])
    batch = jax.vmap(lambda q: sc.self_clearance(chain, acm, q))(qs)
    np.testing.assert_allclose(batch, [float(clear(q)) for q in qs], atol=1e-7)
    caps = jax.vmap(chain.capsules)(qs)
    np.testing.assert_allclose(sc.pair_clearance(caps, acm).min(-1), batch, atol=1e-7)
    assert float(sc.self_clearance(chain, [], zero)) == np.inf


def _colliding_copy(model: mujoco.MjModel, geoms: list[int], filterparent: bool = True) -> mujoco.MjModel:
    """A copy in which only the link capsules collide, with each other (bit 2):
    table, obstacles and visual geoms stay out."""
    m = copy.deepcopy(model)
    m.geom_contype[:] = 0
    m.geom_conaffinity[:] = 0
    m.geom_contype[geoms] = 2
    m.geom_conaffinity[geoms] = 2
    # MuJoCo's broadphase filters bodies first on the union of their geoms' bits
    m.body_contype[:] = 0
    m.body_conaffinity[:] = 0
    for g in geoms:
        m.body_contype[m.geom_bodyid[g]] |= 2
        m.body_conaffinity[m.geom_bodyid[g]] |= 2
    if not filterparent:
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    return m


def _mujoco(model: mujoco.MjModel, geoms: list[int], qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per configuration and pair: MuJoCo's deepest contact dist (inf: no contact)
    and mj_geomDistance."""
    pairs = sc.all_pairs(len(geoms))
    index = {g: k for k, g in enumerate(geoms)}
    contact = np.full((len(qs), len(pairs)), np.inf)
    dist = np.zeros((len(qs), len(pairs)))
    data = mujoco.MjData(model)
    for s, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            k = pairs.index(tuple(sorted((index[c.geom1], index[c.geom2]))))
            contact[s, k] = min(contact[s, k], c.dist)
        for k, (i, j) in enumerate(pairs):
            dist[s, k] = mujoco.mj_geomDistance(model, data, geoms[i], geoms[j], 10.0, None)
    return contact, dist


def test_agrees_with_mujoco():
    scene = mjcf.load_model("scene_reach")  # the task's model: table and obstacles must stay out
    chain = kinematics.chain_from_model(scene)
    geoms = sc.capsule_geoms(scene)
    acm = sc.load_acm(STORED)
    sc.check_acm(acm, scene)
    pairs = sc.all_pairs(len(geoms))
    checked = np.array([r == "checked" for r in acm.reasons])
    adjacent = np.array([r == "adjacent" for r in acm.reasons])
    qs = np.asarray(generate.sample_configurations(scene, N_CONFIGS, seed=1), np.float64)
    ours = np.asarray(jax.jit(jax.vmap(lambda q: sc.pair_clearance(chain.capsules(q), pairs)))(qs))
    contact, dist = _mujoco(_colliding_copy(scene, geoms), geoms, qs)

    # distances: every pair, colliding or not
    assert np.abs(dist - ours).max() < DIST_TOL
    # contacts: MuJoCo's parent filter is the ACM's "adjacent"
    assert not np.isfinite(contact[:, adjacent]).any()
    deep_mj = contact < -TOL
    assert (ours[deep_mj] < 0).all()
    assert np.isfinite(contact[(ours < -TOL) & ~adjacent]).all()
    # where MuJoCo reports a contact its depth is ours
    hit = np.isfinite(contact)
    assert np.abs(contact[hit] - ours[hit]).max() < DIST_TOL
    # per configuration: self-colliding under the ACM, by either
    mj_colliding = (contact[:, checked] < 0).any(axis=1)
    ours_colliding = np.asarray(jax.vmap(lambda q: sc.self_clearance(chain, acm, q))(qs)) < 0
    margin_band = (np.abs(ours[:, checked]) < TOL).any(axis=1)
    assert ((mj_colliding == ours_colliding) | margin_band).all()
    assert 0.3 < ours_colliding.mean() < 0.45
    # without the parent filter MuJoCo reports the adjacent pairs too, all of them
    # overlapping at the joints
    contact_all, _ = _mujoco(_colliding_copy(scene, geoms, filterparent=False), geoms, qs[:50])
    assert np.isfinite(contact_all[:, adjacent]).all()


def test_cli(tmp_path, capsys):
    out = tmp_path / "acm.json"
    assert acm_cli.main(["--samples", "300", "--seed", "2", "--write", str(out)]) == 0
    text = capsys.readouterr().out
    assert "wrist1_link" in text and "self-colliding" in text and "  T  " in text
    acm = sc.load_acm(out)
    assert acm.samples == 300 and acm.seed == 2
    assert acm == generate.compute_acm(mjcf.load_model("aubo_i5"), samples=300, seed=2)
    for argv, msg in ((["--model", "nope"], "no model"), (["--samples", "0"], "--samples 0")):
        assert acm_cli.main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as exit_:
        acm_cli.main(["--samples", "x"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "invalid int" in err and err.count("\n") == 1
