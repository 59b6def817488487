"""Contact-configuration synthesis on the Allegro cube: the 4-sphere reduced model, IK to the hand, the
RA-CTR wrench set's inscribed radius, and the cost V − α r² the sampler minimises."""

import numpy as np
import pytest

from dexray.assets.ctr_systems import allegro_hand, allegro_q0, allegro_reduced
from dexray.planners.ctr import CqdcParams
from dexray.planners.ctr.roadmap import cube_pose
from dexray.planners.ctr.synthesis import ContactSynthesizer, HandKinematics, SynthesisParams, WrenchRadius


@pytest.fixture(scope="module")
def hand():
    return allegro_hand(CqdcParams(h=0.1, kappa=1000.0))


def test_ik_puts_the_fingertips_where_asked(hand):
    kin = HandKinematics(hand)
    rng = np.random.default_rng(0)
    q = allegro_q0(hand)
    target_q = q.copy()
    target_q[hand.qadr_a] = rng.uniform(kin.lo + 0.2, kin.hi - 0.2)  # a reachable posture
    targets = kin.tips(target_q)
    q_ik, err = kin.ik(q, targets)
    assert err < 1e-4
    assert np.all(hand.q_a(q_ik) >= kin.lo - 1e-12) and np.all(hand.q_a(q_ik) <= kin.hi + 1e-12)


def test_wrench_radius_is_zero_without_fingers_and_positive_with_them():
    r = allegro_reduced(CqdcParams(h=0.1, kappa=1000.0))
    wr = WrenchRadius(r, trust_radius=0.01, n_dirs=6, length=0.03)
    q = np.zeros(r.nq)
    q[r.qadr_a] = np.tile([0.0, 0.0, 0.2], 4)  # fingertips far above the cube
    q[12:19] = cube_pose(0.0)
    assert wr(q, r.q_a(q)) < 1e-6  # the palm alone cannot push back in the plane
    # fingertips 1.5 mm off the four side faces at mid height: can push the cube every which way
    tips = np.array([[0.0435, 0, 0.032], [-0.0435, 0, 0.032], [0, 0.0435, 0.032], [0, -0.0435, 0.032]])
    q[r.qadr_a] = tips.reshape(-1)
    assert wr(q, r.q_a(q)) > 0.05


def test_synthesis_returns_the_cheapest_reachable_candidate(hand):
    syn = ContactSynthesizer(hand, SynthesisParams(n_samples=3, value_iters=1))
    q = allegro_q0(hand)
    res = syn.synthesize(q, [cube_pose(np.pi / 16)])
    assert res.n_reachable >= 2 and len(res.candidates) == res.n_reachable
    costs = [c.cost for c in res.candidates]
    assert res.best.cost == min(costs)
    for c in res.candidates:
        assert c.cost == pytest.approx(c.value - syn.p.alpha * c.radius**2)
        assert c.ik_err <= syn.p.ik_tol
    # the scored reduced configuration is the IK'd hand's fingertips, not the sample
    np.testing.assert_allclose(res.best.q_reduced[:12], syn.kin.tips(res.best.q_hand).reshape(-1))
