"""Contact Trust Region (CTR) planning: the CQDC contact model, its primal and dual sensitivities, the
trust-region SOCPs and the CTR-MPC built on them (Suh, Pang, Zhao, Tedrake, IJRR 2025; reviewed in
shared/reference/seed-003-digest.md, CQDC anchors in shared/reference/anchors-ctr.md).

Notation → code
---------------
=====================================  ===========================================================
paper                                   code
=====================================  ===========================================================
q = (q^a, q^o), robot / object          MuJoCo qpos; ``CqdcSystem.idx_a`` / ``idx_o`` (dofs),
                                        ``q_a(q)``; derivatives in tangent coordinates (nv)
u (position command, stiffness Kp)      ``u`` (len ``nu``), ``CqdcSystem.kp``
h                                       ``CqdcParams.h``
P(q) = blkdiag(M̃_o/h, h·Kp)            ``CqdcSystem.Q`` = blkdiag(M̃_o, h²Kp), the velocity form
                                        (δq = h·v, so P = Q/h); M̃_o uses ``mass_scale``
b(q, u)                                 −``tau_h`` (τ_h = [hτ_ext,o; h·Kp(u − q_a)])
J_i(q), c_i(q), K_i (Anitescu cone)     ``ContactSet.cone_jacobian``: J_i = [n̂ᵀJc/μ; T̂ᵀJc],
                                        e_i = (φ_i/(μh), 0, 0); J_i v + e_i ∈ 𝒬³
φ_i (signed distance), n̂_i, T̂_i        ``ContactSet.phi``, ``normal``, ``tangent`` (mj_collision
                                        with pair margins; Jc from mj_jac at the witness points)
λ_i ∈ K_i* (contact force)              ``StepResult.force`` = (f_n, f_t1, f_t2) in the contact
                                        frame; ``lam`` = the cone dual (impulse, λ/h = (μf_n, f_t))
exact CQDC step                         ``CqdcSystem.exact_step`` (Clarabel)
f_κ(q, u), κ (κ → ∞: exact)             ``CqdcSystem.smoothed_step`` (damped Newton on
                                        κ·cost − Σ log barrier); ``CqdcParams.kappa``
A_κ, B_κ = ∂f_κ/∂(q, u)                 ``Sensitivities.A`` (nv×nv), ``.B`` (nv×nu)
C_κ,i, D_κ,i = ∂λ_κ,i/∂(q, u)           ``Sensitivities.C`` (nc,3,nv), ``.D`` (nc,3,nu), of
                                        ``force``; ``geometry="full" | "frozen"`` decides the
                                        q-dependence of J_i, φ_i kept (see ``cqdc``)
ETR  δzᵀΣδz ≤ 1 (Σ = diag(s)²/r²)       ``TrustRegionSocp(kind="etr")``: ‖diag(s_q,s_u)[δq;δu]‖ ≤ r
CTR  = ETR ∩ primal ∩ dual              ``kind="ctr"``
R-CTR = ETR ∩ dual                      ``kind="rctr"`` (the Brief Review's definition)
R-CTR with slack s_i ≥ 0 (Ring Review)  ``kind="rctr_slack"``: the always-feasible fallback
A-CTR / RA-CTR (action-only)            ``action_only=True`` (ellipsoid on δu); T = 1 is the
                                        one-step set with δq = 0
Algorithm 1 (CtrTrajOpt)                ``CtrTrajOpt.solve`` (affine model f_κ + Aδq + Bδu)
Algorithm 2 (CTR-MPC)                   ``CtrMpc.run`` (first input applied, then replan)
Algorithm 3 (MPCProj, second order)     ``stabilise.execute`` on ``plant.MujocoPlant``: modes
                                        "open", "closed", "closed_no_heuristic"
Section 5 ablation, Figure 10 sweep     ``ablation.ablation``, ``ablation.sweep`` (goals from
                                        ``setups.sample_goals``: reachable by construction)
C = V − α r², r: RA-CTR wrench set's    ``synthesis.ContactSynthesizer`` (4-sphere reduced model
inscribed ball (Section 7)              ``assets.ctr_systems.allegro_reduced`` + IK)
Algorithm 4 roadmap (Section 8)         ``roadmap.Roadmap`` / ``EdgeWorker``; ``actor.PlannerActor``
                                        serves ``compute_edge(u, v)``; ``execution`` runs edges on
                                        the plant; CLI ``cluster/ctr_cli.py``, bench
                                        ``cluster/ctr_bench.py``
=====================================  ===========================================================

Where the review contradicts itself (digest §9), the code takes: κ multiplies the cost (row 6); ETR
on δz = (δq, δu) with ‖diag(s)δz‖ ≤ r (row 1); full CTR = ETR ∩ primal ∩ dual and R-CTR = without
the primal (rows 2–3), and the slack form as the failure fallback; the affine linearisation
(row 8); apply the first input, then replan (row 9); the contact cost V − α r² with the wrench
set's inscribed ball (row 11).
The complementarity sign question (row 7) is settled by the velocity form: c_i = φ_i/(μh)·e₁ ≥ 0 at
a gap, so J_i v + e_i ∈ 𝒬³ is Anitescu's φ + h n̂ᵀJc v ≥ μ‖h T̂ᵀJc v‖.
"""

from dexray.planners.ctr.cqdc import ContactSet, CqdcParams, CqdcSystem, Sensitivities, StepResult
from dexray.planners.ctr.socp import LinearisedStep, SocpWeights, TrustRegionSocp
from dexray.planners.ctr.trajopt import CtrMpc, CtrTrajOpt, MpcResult, TrajOptResult

__all__ = [
    "ContactSet",
    "CqdcParams",
    "CqdcSystem",
    "CtrMpc",
    "CtrTrajOpt",
    "LinearisedStep",
    "MpcResult",
    "Sensitivities",
    "SocpWeights",
    "StepResult",
    "TrajOptResult",
    "TrustRegionSocp",
]
