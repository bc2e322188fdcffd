"""Independent finite-element oracle for the flexible link (used by the physics tests).

Written from scratch, sharing nothing with ``flexarm`` except plain numbers:
Euler-Bernoulli beam, Hermite cubic elements with the consistent mass matrix, nodal
degrees of freedom (w, w') at every node.

* :func:`clamped_frequencies`: the beam clamped at x = 0 with a point mass m_p and a
  rotary inertia J_p at x = L (the ``clamped-mass`` problem of ``flexarm.arm.modes``).
* :func:`chain_frequencies`: the whole drive chain.  The beam is described by its *total*
  transverse displacement w(x) = x theta_J + u(x) (the hub-frame deflection u plus the rigid
  rotation of the hub), so its root node has w(0) = 0 and w'(0) = theta_J: the hub rotation
  is the root slope.  The hub inertia J_J sits on that DOF, the motor inertia J_M on an
  extra DOF theta_M, and the harmonic drive adds K (theta_J - theta_M/N)^2 / 2.  A rigid
  rotation x theta has no curvature and is reproduced exactly by cubic elements, so this
  is the linearised (small-motion) chain with no modal truncation at all.

Hermite cubics converge as h^4 in frequency; with 60-80 elements the first modes are
exact to ~1e-9 relative, far below the tolerances the tests ask of flexarm.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def element_matrices(le: float, ei: float, rho_a: float):
    """Stiffness and consistent mass of one Hermite beam element, DOFs (w1, s1, w2, s2)."""
    k = ei / le**3 * np.array([
        [12.0, 6.0 * le, -12.0, 6.0 * le],
        [6.0 * le, 4.0 * le**2, -6.0 * le, 2.0 * le**2],
        [-12.0, -6.0 * le, 12.0, -6.0 * le],
        [6.0 * le, 2.0 * le**2, -6.0 * le, 4.0 * le**2],
    ])
    m = rho_a * le / 420.0 * np.array([
        [156.0, 22.0 * le, 54.0, -13.0 * le],
        [22.0 * le, 4.0 * le**2, 13.0 * le, -3.0 * le**2],
        [54.0, 13.0 * le, 156.0, -22.0 * le],
        [-13.0 * le, -3.0 * le**2, -22.0 * le, 4.0 * le**2],
    ])
    return k, m


def assemble(length: float, ei: float, rho_a: float, n_el: int,
             tip_mass: float = 0.0, tip_inertia: float = 0.0):
    """Global (K, M) of the free-free beam, DOFs (w_0, w'_0, w_1, w'_1, ..., w_n, w'_n).

    The tip mass and rotary inertia are lumped on the last node.
    """
    le = length / n_el
    ke, me = element_matrices(le, ei, rho_a)
    nd = 2 * (n_el + 1)
    K = np.zeros((nd, nd))
    M = np.zeros((nd, nd))
    for e in range(n_el):
        s = slice(2 * e, 2 * e + 4)
        K[s, s] += ke
        M[s, s] += me
    M[-2, -2] += tip_mass
    M[-1, -1] += tip_inertia
    return K, M


def _eig(K, M):
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
    return np.sort(w2)


def clamped_frequencies(length, ei, rho_a, tip_mass=0.0, tip_inertia=0.0, n_el=60):
    """Natural frequencies (rad/s, ascending) of the clamped beam with tip mass/inertia."""
    K, M = assemble(length, ei, rho_a, n_el, tip_mass, tip_inertia)
    keep = slice(2, None)  # clamp: w(0) = w'(0) = 0
    return np.sqrt(_eig(K[keep, keep], M[keep, keep]))


def chain_matrices(length, ei, rho_a, tip_mass, tip_inertia, joint_inertia, motor_inertia,
                   gear_stiffness, gear_ratio, n_el=80):
    """(K, M) of the chain, DOFs (theta_M, theta_J = w'(0), w_1, w'_1, ..., w_n, w'_n)."""
    Kb, Mb = assemble(length, ei, rho_a, n_el, tip_mass, tip_inertia)
    # drop w_0 (the hub axis does not move); w'_0 is the hub angle theta_J
    Kb, Mb = Kb[1:, 1:], Mb[1:, 1:]
    nd = Kb.shape[0] + 1
    K = np.zeros((nd, nd))
    M = np.zeros((nd, nd))
    K[1:, 1:] = Kb
    M[1:, 1:] = Mb
    M[0, 0] += motor_inertia
    M[1, 1] += joint_inertia
    # V_gear = K/2 (theta_J - theta_M / N)^2
    N = gear_ratio
    K[0, 0] += gear_stiffness / N**2
    K[0, 1] -= gear_stiffness / N
    K[1, 0] -= gear_stiffness / N
    K[1, 1] += gear_stiffness
    return K, M


def chain_frequencies(length, ei, rho_a, tip_mass, tip_inertia, joint_inertia, motor_inertia,
                      gear_stiffness, gear_ratio, n_el=80, motor_locked=False):
    """Chain natural frequencies (rad/s, ascending).

    Free chain: the rigid-body mode (0 rad/s) is dropped.  Motor locked: theta_M = 0.
    """
    K, M = chain_matrices(length, ei, rho_a, tip_mass, tip_inertia, joint_inertia,
                          motor_inertia, gear_stiffness, gear_ratio, n_el)
    if motor_locked:
        K, M = K[1:, 1:], M[1:, 1:]
    w2 = _eig(K, M)
    if not motor_locked:
        # the rigid mode: numerically ~0 relative to the stiffest mode
        assert abs(w2[0]) < 1e-8 * w2[-1], w2[0]
        w2 = w2[1:]
    return np.sqrt(w2)


def from_params(p) -> dict:
    """Keyword arguments for the chain functions from an object with ArmParameters' fields."""
    return dict(length=p.length, ei=p.bending_stiffness,
                rho_a=p.density * p.width * p.thickness, tip_mass=p.tip_mass,
                tip_inertia=p.tip_inertia, joint_inertia=p.joint_inertia,
                motor_inertia=p.motor_inertia, gear_stiffness=p.gear_stiffness,
                gear_ratio=p.gear_ratio)
