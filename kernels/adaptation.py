"""Thrust adaptation: a hop-to-hop gain on every rotor's thrust, learned from the apex error.

A deployment-side outer loop around any controller that writes motor commands (docs/ppo.md,
"Endurance"). As the battery sags the same command gives less thrust (the effectiveness
eta = 1 / d(soc) of experiments/fig7_endurance.py); a controller without memory across hops (the
paper's 37-d policy) then hops lower and lower. This loop keeps one gain g per hopper, raises it by
``ki`` per metre the last apex fell short of the command, and rewrites each command u_i so that its
thrust map gives g times the thrust the controller asked for: F_i(u_i') = g F_i(u_i), capped at
F_i(1). Thrust and roll / pitch torque (both linear in the rotor thrusts, paper eq. 8) are restored
together; the controller keeps seeing its own actions, so it meets the vehicle it was trained on.
"""

from __future__ import annotations

import warp as wp


@wp.struct
class ThrustAdaptationParams:
    """Built by ``warphop.adaptation.ThrustAdaptation`` from the asset and its options."""

    c2: wp.vec4
    """Quadratic coefficient of each rotor's thrust map F = c2 u^2 + c1 u + c0 [N] (asset)."""
    c1: wp.vec4
    """Linear coefficient [N] (asset)."""
    c0: wp.vec4
    """Offset [N] (asset)."""
    ki: float
    """Gain change per metre of apex shortfall (command minus apex) at each touchdown [1/m]."""
    gain_min: float
    """Lowest gain."""
    gain_max: float
    """Highest gain."""
    contact_threshold: float
    """c_t = 1[q_s > threshold] [m] (asset; paper eq. 9): the phase the apex is read between."""


@wp.func
def thrust_of(P: ThrustAdaptationParams, j: int, u: float):
    return (P.c2[j] * u + P.c1[j]) * u + P.c0[j]


@wp.func
def command_of(P: ThrustAdaptationParams, j: int, f: float):
    """The command u in [0, 1] whose thrust is ``f`` [N] (inverse of ``thrust_of``, clipped).

    The root of c2 u^2 + c1 u + (c0 - f) = 0 written as 2 (f - c0) / (c1 + sqrt(c1^2 + 4 c2 (f - c0))),
    which has no 0/0 when c2 = 0 and is the increasing branch for either sign of c2."""
    df = f - P.c0[j]
    disc = wp.max(P.c1[j] * P.c1[j] + 4.0 * P.c2[j] * df, 0.0)
    return wp.clamp(2.0 * df / (P.c1[j] + wp.sqrt(disc)), 0.0, 1.0)


@wp.kernel
def adapt_thrust(
    P: ThrustAdaptationParams,
    body_p: wp.array(dtype=wp.vec3),
    leg_q: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    gain: wp.array(dtype=float),
    apex: wp.array(dtype=float),
    flying: wp.array(dtype=int),
    u_target: wp.array(dtype=wp.vec4),
):
    """One control step per hopper: track the flight's highest COM height ``apex`` [m]; at a
    touchdown (flight -> contact) add ``ki`` (z* - apex) to ``gain`` (clamped); then rewrite
    ``u_target`` (the controller's commands in [0, 1], shape (num_envs,)) so each rotor gives
    ``gain`` times the thrust of the controller's command, at most its thrust at u = 1.

    ``body_p`` COM position, world [m]; ``leg_q`` spring compression [m]; ``target`` p* [m];
    ``flying`` 1 while the last step was a flight step. A flight that began before the first
    contact (a drop) counts, so the start height is the apex before the first hop."""
    i = wp.tid()
    z = body_p[i][2]
    in_contact = leg_q[i] > P.contact_threshold
    if not in_contact:
        if flying[i] == 0:
            apex[i] = z
        else:
            apex[i] = wp.max(apex[i], z)
        flying[i] = 1
    elif flying[i] == 1:
        gain[i] = wp.clamp(gain[i] + P.ki * (target[i][2] - apex[i]), P.gain_min, P.gain_max)
        flying[i] = 0
    g = gain[i]
    u = u_target[i]
    out = wp.vec4()
    for j in range(4):
        f = wp.min(g * thrust_of(P, j, u[j]), thrust_of(P, j, 1.0))
        out[j] = command_of(P, j, f)
    u_target[i] = out
