"""The DexGraspNet-style baseline: its torch kinematics and SDF are right, its annealing lowers the energy,
and (slow) it yields grasps that pass dexray's own filters, checked again independently here."""

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from dexray.planners.grasp.baseline import (
    BaselineParams,
    EnergyModel,
    ObjectSDF,
    TorchKinematics,
    baseline_valid_per_s,
    filter_results,
    optimise,
)
from dexray.planners.grasp.collision import CollisionChecker
from dexray.planners.grasp.object_surface import prepare_surface
from dexray.planners.grasp.registry import grasp_hand, grasp_object


@pytest.fixture(scope="module")
def allegro():
    torch.set_num_threads(1)
    return grasp_hand("allegro")[0]


def test_torch_kinematics_matches_numpy(allegro):
    kin = allegro.kin
    q = np.random.default_rng(0).uniform(kin.lower, kin.upper, (5, kin.nq))
    pos, rot = TorchKinematics(kin).forward(torch.as_tensor(q))
    fk = kin.forward(q)
    assert np.allclose(pos.numpy(), fk.body_pos, atol=1e-9)
    assert np.allclose(rot.numpy(), fk.body_rot, atol=1e-9)


def test_object_sdf_sign_and_size():
    sdf = ObjectSDF(trimesh.creation.icosphere(4, 0.03), 4096)
    x = torch.tensor([[0.0, 0.0, 0.025], [0.036, 0.0, 0.0], [0.0, -0.031, 0.0]], dtype=torch.float64)
    d, n = sdf(x)
    # tangent plane of the nearest sample: within 0.3 mm of the true distance this close to the surface
    assert np.allclose(d.numpy(), [-0.005, 0.006, 0.001], atol=3e-4)
    assert np.allclose((n * x).sum(-1).numpy() / x.norm(dim=-1).numpy(), 1.0, atol=0.01)


def test_annealing_lowers_the_energy(allegro):
    mesh = trimesh.creation.capsule(height=0.05, radius=0.012)
    surface = prepare_surface(mesh)
    params = dataclasses.replace(BaselineParams(), batch=16, steps=60)
    rng = np.random.default_rng(1)
    model = EnergyModel(allegro, mesh, surface, params, rng)
    trace = []
    out = optimise(allegro, mesh, surface, params, rng, model, trace)
    # measured: median 45 → 7 over 60 steps; the Metropolis rule never keeps a worse state for long
    assert trace[-1][0] < 0.4 * trace[0][0]
    assert out["q"].shape == (16, allegro.kin.nq) and np.all(np.isfinite(out["energy"]))


@pytest.mark.slow
def test_baseline_yields_grasps_that_pass_dexrays_filters(allegro):
    obj = grasp_object("capsule_tiny")
    result = baseline_valid_per_s(allegro, obj, BaselineParams(), seconds=1.0, seed=0)
    assert result["batches"] == 1 and result["candidates"] == 64
    assert result["valid"] >= 1  # measured 7 of 64 (seed 0)
    # re-check the filters independently on a fresh batch with the same seed
    rng = np.random.default_rng(0)
    params = BaselineParams()
    model = EnergyModel(allegro, obj.mesh, obj.surface, params, rng)
    out = optimise(allegro, obj.mesh, obj.surface, params, rng, model)
    f = filter_results(out, model, CollisionChecker(allegro, obj.parts), obj.surface, params)
    assert f["valid"].sum() == result["valid"]
    assert np.all(f["penetration"][f["valid"]] <= 0.002)
