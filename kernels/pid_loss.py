"""The PID tuning loss as Warp kernels (host side: ``warphop.pid.diff.PIDClosedLoop``).

Per-step event tracking on the simulator's truth (:func:`loss_track`), then a per-environment loss
(:func:`loss_final`). Events (touchdown, lift-off, the lowest point of each stance) use the
simulator's contact indicator c_t (hard, like the metrics); the quantities they pick up (apex
height, touchdown position, energy) are differentiable functions of the state. Energy per hop is
the task's (``warphop.task.cycle_energy``): plant energy between successive lowest points of
stance (paper §III-B), here accumulated step by step. Arrays hold one entry per environment
(length N).
"""

from __future__ import annotations

import warp as wp


@wp.struct
class LossMemory:
    """Per-environment accumulators of one rollout."""

    energy: float
    """Plant electrical energy so far [J]."""
    c_prev: float
    """Contact indicator of the previous step."""
    hopped: float
    """1 after the first lift-off (later flights are hops)."""
    z_max: float
    """Highest COM height of the current flight [m]."""
    apex_sq: float
    """Sum over hop apexes of (apex - z*)^2 [m^2]."""
    apex_abs: float
    """Sum over hop apexes of |apex - z*| [m]."""
    land_sq: float
    """Sum over post-lift-off touchdowns of the squared xy distance to the target [m^2]."""
    land_abs: float
    """Sum of the radial landing errors [m]."""
    n_hops: float
    """Counted hops (touchdowns after a lift-off)."""
    n_td: float
    """Touchdowns, the first landing of the start included."""
    stance: float
    """1 during a stance that began inside the rollout (its lowest point is being tracked)."""
    z_low: float
    """Lowest COM height of the current stance so far [m]."""
    e_low: float
    """Energy at that lowest point [J]."""
    n_low: float
    """Completed stances: cycle boundaries (lowest points) so far."""
    e_first: float
    """Energy at the first cycle boundary [J]."""
    e_last: float
    """Energy at the last cycle boundary [J]."""
    failed: float
    """1 once the termination r_term of paper Table III holds (z < z_fail or q_x^2 + q_y^2 > tilt_fail)."""


@wp.struct
class LossWeights:
    """Weights and thresholds of the tuning loss (``warphop.pid.tune.TuneConfig``)."""

    energy: float
    """Per joule of plant energy per hop."""
    apex: float
    """Per m^2 of mean squared apex error."""
    landing: float
    """Per m^2 of mean squared landing error."""
    failure: float
    """Added when a rollout fails (terminates or completes no hop)."""
    z_fail: float
    """Termination height [m] (paper Table III, r_term: 0.05)."""
    tilt_fail: float
    """Termination tilt q_x^2 + q_y^2 (paper Table III, r_term: 0.5)."""


@wp.kernel
def loss_reset(body_p: wp.array(dtype=wp.vec3), contact: wp.array(dtype=float), mem: wp.array(dtype=LossMemory)):
    i = wp.tid()
    m = LossMemory()
    m.c_prev = contact[i]
    m.z_max = body_p[i][2]
    mem[i] = m


@wp.kernel
def loss_track(
    dt: float,
    W: LossWeights,
    mem_in: wp.array(dtype=LossMemory),
    body_p: wp.array(dtype=wp.vec3),
    body_q: wp.array(dtype=wp.quat),
    contact: wp.array(dtype=float),
    power: wp.array(dtype=float),
    target: wp.array(dtype=wp.vec3),
    mem_out: wp.array(dtype=LossMemory),
):
    """Accumulate one step: energy, apexes and landing errors at touchdowns after a lift-off, and the
    energy at each stance's lowest point (a cycle boundary, committed at the stance's lift-off)."""
    i = wp.tid()
    m = mem_in[i]
    p = body_p[i]
    q = body_q[i]
    c = contact[i]
    tgt = target[i]
    energy = m.energy + power[i] * dt
    air = 1.0 - c
    lift = m.c_prev * air  # lift-off this step
    td = (1.0 - m.c_prev) * c  # touchdown this step
    count = td * m.hopped
    err = m.z_max - tgt[2]
    dxy = wp.vec2(p[0] - tgt[0], p[1] - tgt[1])
    d2 = wp.dot(dxy, dxy)
    o = LossMemory()
    o.energy = energy
    o.apex_sq = m.apex_sq + count * err * err
    o.apex_abs = m.apex_abs + count * wp.abs(err)
    o.land_sq = m.land_sq + count * d2
    o.land_abs = m.land_abs + count * wp.sqrt(d2 + 1.0e-12)
    # the lowest point of each stance that began inside the rollout (first minimum, as
    # warphop.metrics.cycle_boundaries); the boundary counts once the stance has ended
    lower = td > 0.0 or (m.stance > 0.0 and c > 0.0 and p[2] < m.z_low)
    z_low = wp.where(lower, p[2], m.z_low)
    e_low = wp.where(lower, energy, m.e_low)
    commit = m.stance > 0.0 and lift > 0.0
    o.z_low = z_low
    o.e_low = e_low
    o.stance = wp.where(td > 0.0, 1.0, wp.where(lift > 0.0, 0.0, m.stance))
    o.e_first = wp.where(commit and m.n_low == 0.0, e_low, m.e_first)
    o.e_last = wp.where(commit, e_low, m.e_last)
    o.n_low = m.n_low + wp.where(commit, 1.0, 0.0)
    o.n_td = m.n_td + td
    o.n_hops = m.n_hops + count
    o.hopped = wp.max(m.hopped, lift)
    # the apex of the current flight: restart at lift-off, then the running maximum
    o.z_max = wp.where(lift > 0.0, p[2], wp.where(air > 0.0, wp.max(m.z_max, p[2]), m.z_max))
    tilt = q[0] * q[0] + q[1] * q[1]
    o.failed = wp.where(p[2] < W.z_fail or tilt > W.tilt_fail, 1.0, m.failed)
    o.c_prev = c
    mem_out[i] = o


@wp.kernel
def loss_final(
    W: LossWeights,
    mem: wp.array(dtype=LossMemory),
    target: wp.array(dtype=wp.vec3),
    loss_env: wp.array(dtype=float),
    terms: wp.array(dtype=wp.vec4),
    loss: wp.array(dtype=float),
):
    """Per-environment loss and its terms (energy per hop [J], apex MSE [m^2], landing MSE [m^2],
    failed); ``loss`` gets the batch mean.

    Energy per hop (``warphop.task.cycle_energy``): the plant energy between the first and the last
    lowest point of stance over the cycles between them (whole hop cycles only: energy spent
    outside them, whose share of a cycle depends on where the rollout starts and ends, is not
    counted). A rollout with fewer than two completed stances or no hop apex fails.
    """
    i = wp.tid()
    m = mem[i]
    n = wp.max(m.n_hops, 1.0)
    cycles = m.n_low - 1.0
    e_hop = wp.where(cycles > 0.0, (m.e_last - m.e_first) / wp.max(cycles, 1.0), 0.0)
    apex = m.apex_sq / n
    land = m.land_sq / n
    fail = wp.where(m.failed > 0.0 or m.n_hops == 0.0 or cycles <= 0.0, 1.0, 0.0)
    L = W.energy * e_hop + W.apex * apex + W.landing * land + W.failure * fail
    loss_env[i] = L
    terms[i] = wp.vec4(e_hop, apex, land, fail)
    wp.atomic_add(loss, 0, L / float(mem.shape[0]))


@wp.kernel
def terminal_loss(
    body_p: wp.array(dtype=wp.vec3),
    body_v: wp.array(dtype=wp.vec3),
    c_p: wp.vec3,
    c_v: wp.vec3,
    loss_env: wp.array(dtype=float),
    loss: wp.array(dtype=float),
):
    """Adds c_p . p + c_v . v of the final state to each environment's loss (and the batch mean):
    a pose functional for gradient checks over segments without hops."""
    i = wp.tid()
    x = wp.dot(c_p, body_p[i]) + wp.dot(c_v, body_v[i])
    loss_env[i] = loss_env[i] + x
    wp.atomic_add(loss, 0, x / float(body_p.shape[0]))
