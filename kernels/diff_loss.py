"""Loss kernels of the differentiable rollouts (:class:`warphop.diff.DiffRollout`): scalar
functionals of a state, accumulated into a one-element ``loss`` array on the tape."""

from __future__ import annotations

import warp as wp


@wp.kernel
def loss_height(body_p: wp.array(dtype=wp.vec3), weight: float, loss: wp.array(dtype=float)):
    """loss += weight * sum_i z_i, over the N body COM positions ``body_p`` [m]."""
    i = wp.tid()
    wp.atomic_add(loss, 0, weight * body_p[i][2])


@wp.kernel
def loss_position(
    body_p: wp.array(dtype=wp.vec3), leg_q: wp.array(dtype=float), c: wp.vec3, c_leg: float, loss: wp.array(dtype=float)
):
    """loss += sum_i (c . p_i + c_leg q_s,i): a linear functional of the final configuration, body
    COM positions ``body_p`` (N,) [m] and leg compressions ``leg_q`` (N,) [m]."""
    i = wp.tid()
    wp.atomic_add(loss, 0, wp.dot(c, body_p[i]) + c_leg * leg_q[i])
