"""Electrical plant of the hopper as Warp kernels: four PWM-driven brushed DC motors on one 1S LiPo.

This stands in for the paper's INA260 measurement (P_elec = V_bat I, §II-G and §III-B; docs/power.md). Per motor j, with PWM
duty ``D_j = clip(u_j, 0, 1)``, rotor speed ``W_j`` [rad/s] and battery terminal voltage ``V``:

    back-EMF          e_j = k_e W_j
    motor current     i_j = max(0, (D_j V - e_j) / R)          R = armature + driver resistance
    rotor             J dW_j/dt = k_e i_j - k_Q W_j^2 - b W_j   (aero drag torque + viscous friction)
    thrust            T_j = t2 W_j^2 + t1 W_j + t0              (identified static-thrust curve)
    battery current   I = I_q + sum_j D_j i_j                   (chopper: the battery sees the motor
                                                                 current only during the on-time)
    terminal voltage  V = OCV(soc) - R_int I
    state of charge   d soc/dt = -OCV(soc) I / E_cap             (E_cap in joules)
    measured power    P = V I

The motor inductance is neglected (L/R ~ 0.1 ms << the 1 ms substep) and the driver is a
single low-side switch with a freewheeling diode, so the motor current cannot reverse: when the
back-EMF exceeds the average drive voltage (a PWM step down) the rotor coasts on its drag with
i = 0. Current and voltage are coupled through the battery; the kernel solves that algebraic loop
exactly for the set of conducting motors with three statically unrolled active-set passes.

``OCV(soc)`` is a table on a uniform soc grid (the host resamples the asset's table onto it).

Kernels:
  * :func:`make_plant_step_kernel` -- one control step for N environments, ``substeps`` explicit
    Euler substeps statically unrolled; double-buffered state, differentiable with ``wp.Tape``
    with respect to the command (and the parameters' arrays).
  * :func:`make_plant_series_kernel` -- a whole PWM time series per environment in one launch
    (dynamic time loop, not for tapes): the bench and validation records use it.
"""

from __future__ import annotations

import functools

import warp as wp

from warphop.kernels.dynamics import delayed_target


@wp.struct
class PlantParams:
    """Electrical plant parameters read from the asset's ``/Hopper/Power`` prim (SI units)."""

    r_total: float
    """Armature + driver (switch, wiring) resistance in the motor loop [ohm]."""
    k_e: float
    """Back-EMF constant = torque constant [V s/rad] = [N m/A]."""
    j_rotor: float
    """Rotor + propeller inertia about the spin axis [kg m^2]."""
    k_drag: float
    """Aerodynamic drag torque coefficient: Q = k_drag W^2 [N m s^2]."""
    b_visc: float
    """Viscous bearing/brush friction [N m s]."""
    thrust_c2: float
    """Static thrust curve T = c2 W^2 + c1 W + c0: c2 [N s^2]."""
    thrust_c1: float
    """c1 [N s]."""
    thrust_c0: float
    """c0 [N] (the same empirical regression offset as the paper's thrust map)."""
    r_int: float
    """Battery internal resistance (cell + connector) [ohm]."""
    i_quiescent: float
    """Flight controller, radio and driver quiescent current [A]."""
    e_cap: float
    """Usable battery energy from soc 1 to 0 [J]."""


@wp.func
def ocv_lookup(soc: float, table: wp.array(dtype=float)):
    """Open-circuit voltage on a uniform soc grid over [0, 1] (linear interpolation, clamped)."""
    n = table.shape[0]
    x = wp.clamp(soc, 0.0, 1.0) * float(n - 1)
    k = wp.min(int(x), n - 2)
    f = x - float(k)
    return table[k] * (1.0 - f) + table[k + 1] * f


@wp.func
def ocv_slope(soc: float, table: wp.array(dtype=float)):
    """d OCV / d soc of :func:`ocv_lookup` [V], with Warp's clamp rule (zero outside [0, 1), so zero
    at a full battery)."""
    n = table.shape[0]
    x = wp.clamp(soc, 0.0, 1.0) * float(n - 1)
    k = wp.min(int(x), n - 2)
    slope = float(0.0)
    if soc >= 0.0 and soc < 1.0:
        slope = (table[k + 1] - table[k]) * float(n - 1)
    return slope


@wp.func
def _active(D: float, e: float, V: float):
    if D * V > e:
        return 1.0
    return 0.0


@wp.func
def battery_terms(P: PlantParams, D: wp.vec4, e: wp.vec4, ocv: float, Vg: float):
    """Which motors conduct at voltage ``Vg`` (a_j in {0, 1}) and the numerator and denominator of
    the terminal voltage V = num / den that this active set gives."""
    a = wp.vec4(_active(D[0], e[0], Vg), _active(D[1], e[1], Vg), _active(D[2], e[2], Vg), _active(D[3], e[3], Vg))
    g = P.r_int / P.r_total
    num = ocv - P.r_int * P.i_quiescent
    den = 1.0
    for j in range(wp.static(4)):
        num = num + g * a[j] * D[j] * e[j]
        den = den + g * a[j] * D[j] * D[j]
    return a, num, den


@wp.func
def battery_pass(P: PlantParams, D: wp.vec4, e: wp.vec4, ocv: float, Vg: float):
    """One active-set pass: the terminal voltage given which motors conduct at voltage ``Vg``."""
    a, num, den = battery_terms(P, D, e, ocv, Vg)
    return num / den


@wp.func
def electrical(P: PlantParams, D: wp.vec4, W: wp.vec4, ocv: float):
    """Terminal voltage V, battery current I and motor currents i for duties D and speeds W."""
    e = P.k_e * W
    V = ocv
    V = battery_pass(P, D, e, ocv, V)
    V = battery_pass(P, D, e, ocv, V)
    V = battery_pass(P, D, e, ocv, V)
    i = wp.vec4(
        wp.max(0.0, (D[0] * V - e[0]) / P.r_total),
        wp.max(0.0, (D[1] * V - e[1]) / P.r_total),
        wp.max(0.0, (D[2] * V - e[2]) / P.r_total),
        wp.max(0.0, (D[3] * V - e[3]) / P.r_total),
    )
    I = P.i_quiescent + wp.dot(D, i)
    V = ocv - P.r_int * I
    return V, I, i


# Hand-written adjoints (``wp.func_grad``). Warp's generated adjoint of the plant step replays each
# nested function once more per nesting level (the three active-set passes run five times); these
# replay the forward once and apply the transposed Jacobian directly (the measured adjoint/forward
# ratios of both are in docs/benchmarks.md, "PID gradient vs forward rollout").
# tests/test_adjoints.py checks them against Warp's own adjoint of the same code.


@wp.func
def electrical_vjp(P: PlantParams, D: wp.vec4, W: wp.vec4, ocv: float, adj_V: float, adj_I: float, adj_i: wp.vec4):
    """Vector-Jacobian product of :func:`electrical`: (dL/dD, dL/dW, dL/docv) for output adjoints
    (adj_V, adj_I, adj_i).

    The active set is piecewise constant, so the derivative is that of the last pass at its active
    set: V = num / den with num = OCV - R_int I_q + g sum a_j D_j e_j, den = 1 + g sum a_j D_j^2,
    g = R_int / R, then i_j = max(0, (D_j V - e_j) / R), I = I_q + D . i, V_out = OCV - R_int I.
    """
    e = P.k_e * W
    V = ocv
    V = battery_pass(P, D, e, ocv, V)
    V = battery_pass(P, D, e, ocv, V)
    a, num, den = battery_terms(P, D, e, ocv, V)
    V3 = num / den
    g = P.r_int / P.r_total
    inv_r = 1.0 / P.r_total
    adj_It = adj_I - P.r_int * adj_V  # battery current, directly and through V_out
    adj_D = wp.vec4(0.0)
    adj_e = wp.vec4(0.0)
    adj_V3 = float(0.0)
    for j in range(wp.static(4)):
        x = (D[j] * V3 - e[j]) / P.r_total
        adj_D[j] = wp.max(0.0, x) * adj_It
        if x >= 0.0:  # Warp's max(0, x) passes the gradient at x = 0 too
            t = (adj_i[j] + D[j] * adj_It) * inv_r
            adj_D[j] = adj_D[j] + t * V3
            adj_V3 = adj_V3 + t * D[j]
            adj_e[j] = -t
    adj_num = adj_V3 / den
    adj_den = -adj_num * V3
    for j in range(wp.static(4)):
        adj_D[j] = adj_D[j] + g * a[j] * (adj_num * e[j] + 2.0 * adj_den * D[j])
        adj_e[j] = adj_e[j] + g * a[j] * adj_num * D[j]
    return adj_D, P.k_e * adj_e, adj_V + adj_num


@wp.func_grad(electrical)
def adj_electrical(P: PlantParams, D: wp.vec4, W: wp.vec4, ocv: float, adj_V: float, adj_I: float, adj_i: wp.vec4):
    aD, aW, aocv = electrical_vjp(P, D, W, ocv, adj_V, adj_I, adj_i)
    wp.adjoint[D] += aD
    wp.adjoint[W] += aW
    wp.adjoint[ocv] += aocv


@wp.func
def rotor_rate(P: PlantParams, W: wp.vec4, i: wp.vec4):
    """dW/dt [rad/s^2] from motor torque, aerodynamic drag and friction."""
    drag = P.k_drag * wp.cw_mul(W, W) + P.b_visc * W
    return (P.k_e * i - drag) / P.j_rotor


@wp.func
def thrust_curve(P: PlantParams, W: wp.vec4):
    one = wp.vec4(1.0, 1.0, 1.0, 1.0)
    return P.thrust_c2 * wp.cw_mul(W, W) + P.thrust_c1 * W + P.thrust_c0 * one


@wp.func
def clip_duty(u: wp.vec4):
    return wp.vec4(wp.clamp(u[0], 0.0, 1.0), wp.clamp(u[1], 0.0, 1.0), wp.clamp(u[2], 0.0, 1.0), wp.clamp(u[3], 0.0, 1.0))


@wp.func
def nonneg4(W: wp.vec4):
    return wp.vec4(wp.max(W[0], 0.0), wp.max(W[1], 0.0), wp.max(W[2], 0.0), wp.max(W[3], 0.0))


@wp.func
def plant_substep(P: PlantParams, ocv_table: wp.array(dtype=float), D: wp.vec4, W: wp.vec4, soc: float, h: float):
    """One explicit-Euler substep of rotor speeds W [rad/s] and state of charge at duty D."""
    ocv = ocv_lookup(soc, ocv_table)
    V, I, i = electrical(P, D, W, ocv)
    return nonneg4(W + h * rotor_rate(P, W, i)), wp.max(soc - h * ocv * I / P.e_cap, 0.0)


@wp.func_grad(plant_substep)
def adj_plant_substep(
    P: PlantParams,
    ocv_table: wp.array(dtype=float),
    D: wp.vec4,
    W: wp.vec4,
    soc: float,
    h: float,
    adj_W_new: wp.vec4,
    adj_soc_new: float,
):
    ocv = ocv_lookup(soc, ocv_table)
    V, I, i = electrical(P, D, W, ocv)
    W_pre = W + h * rotor_rate(P, W, i)
    soc_pre = soc - h * ocv * I / P.e_cap
    # W_new = max(W_pre, 0), soc_new = max(soc_pre, 0): the gradient passes where the argument is > 0
    inv_j = 1.0 / P.j_rotor
    adj_W = wp.vec4(0.0)
    adj_i = wp.vec4(0.0)
    for j in range(wp.static(4)):
        if W_pre[j] > 0.0:
            adj_W[j] = adj_W_new[j] * (1.0 - h * inv_j * (2.0 * P.k_drag * W[j] + P.b_visc))
            adj_i[j] = adj_W_new[j] * (h * P.k_e * inv_j)
    adj_pre = float(0.0)
    if soc_pre > 0.0:
        adj_pre = adj_soc_new
    aD, aW, aocv = electrical_vjp(P, D, W, ocv, 0.0, -adj_pre * h * ocv / P.e_cap, adj_i)
    aocv = aocv - adj_pre * h * I / P.e_cap
    wp.adjoint[D] += aD
    wp.adjoint[W] += adj_W + aW
    wp.adjoint[soc] += adj_pre + aocv * ocv_slope(soc, ocv_table)


@wp.func
def plant_readout(P: PlantParams, ocv_table: wp.array(dtype=float), D: wp.vec4, W: wp.vec4, soc: float):
    """Terminal voltage [V], battery current [A] and motor currents [A] at the current state."""
    return electrical(P, D, W, ocv_lookup(soc, ocv_table))


@functools.lru_cache(maxsize=None)
def make_plant_step_kernel(substeps: int):
    """Kernel advancing the plant of every environment by one step ``dt`` with the duty held.

    Reported voltage, current, power, thrust and motor currents are those at the end of the step
    (state after the step, duty of the step), like an instantaneous INA260 reading.
    """
    S = int(substeps)

    @wp.kernel(module="unique")
    def plant_step(
        P: PlantParams,
        ocv_table: wp.array(dtype=float),
        u_cmd: wp.array(dtype=wp.vec4),
        dt: float,
        w_in: wp.array(dtype=wp.vec4),
        soc_in: wp.array(dtype=float),
        w_out: wp.array(dtype=wp.vec4),
        soc_out: wp.array(dtype=float),
        v_out: wp.array(dtype=float),
        i_out: wp.array(dtype=float),
        p_out: wp.array(dtype=float),
        thrust_out: wp.array(dtype=wp.vec4),
        imotor_out: wp.array(dtype=wp.vec4),
    ):
        n = wp.tid()
        D = clip_duty(u_cmd[n])
        W = w_in[n]
        soc = soc_in[n]
        h = dt / float(S)
        for _s in range(wp.static(S)):
            W, soc = plant_substep(P, ocv_table, D, W, soc, h)
        V, I, i = plant_readout(P, ocv_table, D, W, soc)
        w_out[n] = W
        soc_out[n] = soc
        v_out[n] = V
        i_out[n] = I
        p_out[n] = V * I
        thrust_out[n] = thrust_curve(P, W)
        imotor_out[n] = i

    return plant_step


@functools.lru_cache(maxsize=None)
def make_plant_series_kernel(substeps: int):
    """Kernel running a (N, T) series of duties: sample k holds the state after step k."""
    S = int(substeps)

    @wp.kernel(module="unique")
    def plant_series(
        P: PlantParams,
        ocv_table: wp.array(dtype=float),
        u_series: wp.array2d(dtype=wp.vec4),
        dt: float,
        w0: wp.array(dtype=wp.vec4),
        soc0: wp.array(dtype=float),
        w_out: wp.array2d(dtype=wp.vec4),
        soc_out: wp.array2d(dtype=float),
        v_out: wp.array2d(dtype=float),
        i_out: wp.array2d(dtype=float),
        p_out: wp.array2d(dtype=float),
        thrust_out: wp.array2d(dtype=wp.vec4),
        imotor_out: wp.array2d(dtype=wp.vec4),
    ):
        n = wp.tid()
        W = w0[n]
        soc = soc0[n]
        h = dt / float(S)
        T = u_series.shape[1]
        for t in range(T):
            D = clip_duty(u_series[n, t])
            for _s in range(wp.static(S)):
                W, soc = plant_substep(P, ocv_table, D, W, soc, h)
            V, I, i = plant_readout(P, ocv_table, D, W, soc)
            w_out[n, t] = W
            soc_out[n, t] = soc
            v_out[n, t] = V
            i_out[n, t] = I
            p_out[n, t] = V * I
            thrust_out[n, t] = thrust_curve(P, W)
            imotor_out[n, t] = i

    return plant_series


@wp.kernel
def delayed_command(
    motor_hist: wp.array2d(dtype=wp.vec4),
    motor_delay: wp.array(dtype=wp.int32),
    u_target: wp.array(dtype=wp.vec4),
    out: wp.array(dtype=wp.vec4),
):
    """PWM at the motor driver during the next simulator step: u_target[t - d] (the simulator's
    history column d - 1 before the step; this step's target when d = 0)."""
    i = wp.tid()
    out[i] = delayed_target(motor_delay[i], u_target[i], motor_hist, i)
