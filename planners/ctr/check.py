"""Finite-difference references for the CQDC sensitivities (used by the tests and the bench).

``fd_sensitivities`` differences the *whole* smoothed step (collision detection, Jacobians and the
Newton solve rerun at every perturbed point) with central differences of step ε in tangent
coordinates. With ``frozen=True`` it differences the frozen-geometry model instead (the contact
geometry of the nominal point carried to first order, ``CqdcSystem.linearised_contacts``), whose
exact derivative is the ``geometry="frozen"`` IFT result.
"""

from __future__ import annotations

import numpy as np

from dexray.planners.ctr.cqdc import CqdcSystem, Sensitivities


def fd_sensitivities(
    system: CqdcSystem, q: np.ndarray, u: np.ndarray, kappa: float, eps: float = 1e-6, frozen: bool = False
) -> Sensitivities:
    nominal = system.smoothed_step(q, u, kappa)
    cs = nominal.contacts
    nv, nu, nc = system.nv, system.nu, cs.n

    def step(qq, uu):
        if frozen:
            return system.smoothed_step(qq, uu, kappa, contacts=system.linearised_contacts(qq, cs, q))
        r = system.smoothed_step(qq, uu, kappa)
        if r.contacts.keys != cs.keys:
            raise RuntimeError("the contact set changed within ±ε; pick a configuration away from the margin")
        return r

    def diff(p, m):
        return (system.difference(nominal.q_next, p.q_next) - system.difference(nominal.q_next, m.q_next)) / (
            2 * eps
        )

    A, B = np.zeros((nv, nv)), np.zeros((nv, nu))
    C, D = np.zeros((nc, 3, nv)), np.zeros((nc, 3, nu))
    for k in range(nv):
        dq = np.zeros(nv)
        dq[k] = eps
        p, m = step(system.integrate(q, dq), u), step(system.integrate(q, -dq), u)
        A[:, k] = diff(p, m)
        C[:, :, k] = (p.force - m.force) / (2 * eps)
    for k in range(nu):
        du = np.zeros(nu)
        du[k] = eps
        p, m = step(q, u + du), step(q, u - du)
        B[:, k] = diff(p, m)
        D[:, :, k] = (p.force - m.force) / (2 * eps)
    return Sensitivities(A, B, C, D, "fd-frozen" if frozen else "fd")


def relative_errors(a: Sensitivities, b: Sensitivities) -> dict[str, float]:
    """‖X_a − X_b‖_F / ‖X_b‖_F for X ∈ {A, B, C, D}."""
    out = {}
    for name in "ABCD":
        x, y = getattr(a, name), getattr(b, name)
        ny = np.linalg.norm(y)
        out[name] = float(np.linalg.norm(x - y) / ny) if ny > 0 else float(np.linalg.norm(x - y))
    return out
