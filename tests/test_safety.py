"""Safety supervisor (paper §II-M): each rule zeroes the PWM when, and only when, it should.

Unit tests drive :class:`SafetySupervisor` with synthetic inputs; the fault-injection tests run
the whole estimated loop (scripted hopper, motion-capture dropouts off so the timing is exact)
with a fault just inside and just outside each bound. Fault windows start half a tick before a
tick (0.0975 s) so no boundary depends on float rounding.
"""

import math

import numpy as np
import pytest

import warphop
from warphop.estimation import EstimatedController, FaultConfig, MocapConfig, SafetyConfig, SafetySupervisor, sample_health
from warphop.estimation.safety import COMMAND, H_BOUNDS, H_INNOVATION, H_MOCAP_AGE, H_NONFINITE, IMU_AGE, RADIO, UNHEALTHY
from warphop.rollout import run_rollout

LEVEL = np.array([[1.0, 0.0, 0.0, 0.0]])


def _healthy_inputs():
    return dict(
        p=np.array([[0.0, 0.0, 1.0]]),
        v=np.zeros((1, 3)),
        q_wxyz=LEVEL,
        finite=np.array([True]),
        rejected=np.array([False]),
        mocap_age_s=np.array([0.01]),
    )


@pytest.mark.parametrize(
    "change, bit",
    [
        ({}, 0),
        ({"p": np.array([[np.nan, 0.0, 1.0]])}, H_NONFINITE),
        ({"finite": np.array([False])}, H_NONFINITE),
        ({"p": np.array([[6.0, 0.0, 1.0]])}, H_BOUNDS),
        ({"p": np.array([[0.0, 0.0, -0.2]])}, H_BOUNDS),
        ({"v": np.array([[0.0, 0.0, -11.0]])}, H_BOUNDS),
        ({"q_wxyz": np.array([[math.cos(0.6), math.sin(0.6), 0.0, 0.0]])}, H_BOUNDS),  # 68.8 deg tilt
        ({"rejected": np.array([True])}, H_INNOVATION),
        ({"mocap_age_s": np.array([0.030])}, H_MOCAP_AGE),
        ({"mocap_age_s": np.array([0.025])}, 0),  # at the bound is still healthy
    ],
)
def test_sample_health_bits(change, bit):
    args = _healthy_inputs()
    args.update(change)
    assert sample_health(SafetyConfig(), **args).tolist() == [bit]


def test_three_consecutive_unhealthy_samples_trip_not_two():
    s = SafetySupervisor(SafetyConfig(), 2)
    ok = np.zeros(2)
    # env 0: bad, bad, good repeated (never three in a row); env 1: bad from tick 5 on
    for k in range(12):
        h = np.array([H_BOUNDS if k % 3 != 2 else 0, H_BOUNDS if k >= 5 else 0])
        s.tick(k * 0.005, h, ok, ok)
        assert not s.tripped[0]
        assert s.tripped[1] == (k >= 7)
    assert s.reason.tolist() == [0, UNHEALTHY] and s.trip_time[1] == pytest.approx(7 * 0.005)
    assert s.apply(np.full((2, 4), 0.7)).tolist() == [[0.7] * 4, [0.0] * 4]


@pytest.mark.parametrize("age, trips", [(0.049, False), (0.050, False), (0.0501, True)])
def test_imu_age_rule(age, trips):
    s = SafetySupervisor(SafetyConfig(), 1)
    s.tick(0.0, np.zeros(1), np.array([age]), np.zeros(1))
    assert bool(s.tripped[0]) == trips and (s.reason[0] == IMU_AGE) == trips


@pytest.mark.parametrize("age, trips", [(0.030, False), (0.0301, True)])
def test_radio_age_rule(age, trips):
    s = SafetySupervisor(SafetyConfig(), 1)
    s.tick(0.0, np.zeros(1), np.zeros(1), np.array([age]))
    assert bool(s.tripped[0]) == trips and (s.reason[0] == RADIO) == trips


def test_command_rule_fires_on_a_received_non_finite_command_only():
    s = SafetySupervisor(SafetyConfig(), 3)
    u = np.array([[0.5] * 4, [np.nan, 0.5, 0.5, 0.5], [np.inf, 0.5, 0.5, 0.5]])
    s.check_command(0.1, u, received=np.array([True, False, True]))  # env 1's NaN never arrived
    assert s.tripped.tolist() == [False, False, True] and s.reason[2] == COMMAND
    assert np.all(s.apply(u) == np.array([[0.5] * 4, [0.0, 0.5, 0.5, 0.5], [0.0] * 4]))  # motors never see NaN


def test_unlatched_supervisor_recovers():
    s = SafetySupervisor(SafetyConfig(latch=False), 1)
    z = np.zeros(1)
    s.tick(0.0, z, np.array([0.06]), z)
    assert s.tripped[0]
    s.tick(0.005, z, z, z)
    assert not s.tripped[0] and math.isnan(s.trip_time[0])
    s2 = SafetySupervisor(SafetyConfig(latch=True), 1)
    s2.tick(0.0, z, np.array([0.06]), z)
    s2.tick(0.005, z, z, z)
    assert s2.tripped[0]


# ---------------------------------------------------------------------------- fault injection in the loop
def _run_fault(faults: FaultConfig, duration=0.3, num_envs=2, log_ticks=False):
    sim = warphop.Simulator(num_envs=num_envs)
    ctrl = EstimatedController("scripted", seed=5, faults=faults, mocap=MocapConfig(dropout_prob=0.0), log_ticks=log_ticks)
    arrays = run_rollout(sim, ctrl, duration, init_pos=(0.0, 0.0, 1.0), plant=False)
    return ctrl, arrays


T0 = 0.0975


@pytest.mark.parametrize(
    "fault, just_inside, just_outside, reason, trip_at",
    [
        # 6 captures lost: ticks 0.125, 0.130, 0.135 see a pose older than 25 ms -> 3 unhealthy samples
        ("mocap_outage", 0.025, 0.030, UNHEALTHY, 0.135),
        # 3 displaced captures fail the innovation gate on arrival at 0.110, 0.115, 0.120
        ("mocap_outlier", 0.010, 0.015, UNHEALTHY, 0.120),
        # the last sample before the stall is at 0.095; at 0.150 it is 55 ms old
        ("imu_stall", 0.050, 0.055, IMU_AGE, 0.150),
        # packets at 0.10, 0.11, 0.12 lost: at tick 0.125 the last one (0.09) is 35 ms old
        ("radio_outage", 0.020, 0.030, RADIO, 0.125),
        # a NaN command at 0.10 reaches the vehicle
        ("command_fault", 0.0, 0.005, COMMAND, 0.100),
    ],
)
def test_fault_trips_when_and_only_when_it_should(fault, just_inside, just_outside, reason, trip_at):
    """A fault just within the rule's bound never zeroes the PWM; just beyond it, it trips that
    rule at the expected tick, only in the faulted environment, and the PWM is zero from then on."""
    ok_ctrl, _ = _run_fault(FaultConfig(envs=(1,), **{f"{fault}_start_s": T0, f"{fault}_duration_s": just_inside}))
    assert not ok_ctrl.stack.safety.tripped.any(), ok_ctrl.stack.safety.reason_names()
    ctrl, arrays = _run_fault(FaultConfig(envs=(1,), **{f"{fault}_start_s": T0, f"{fault}_duration_s": just_outside}))
    s = ctrl.stack.safety
    assert s.tripped.tolist() == [False, True]
    assert s.reason[1] == reason, s.reason_names()
    assert s.trip_time[1] == pytest.approx(trip_at, abs=1e-6)
    k = int(np.ceil(trip_at / 0.01 - 1e-6))  # first control step at or after the trip
    assert np.all(arrays["u_target"][k + 1 :, 1] == 0.0)  # sample k + 1 holds step k's command
    assert np.any(arrays["u_target"][k + 1 :, 0] > 0.0)  # the healthy environment flies on


def test_random_packet_loss_trips_exactly_when_a_packet_is_too_old():
    """Random 20 % packet loss over 16 environments: each environment trips on RADIO at the first
    tick where its newest packet is more than 30 ms old, and an environment where that never
    happens never trips."""
    ctrl, _ = _run_fault(FaultConfig(radio_loss_prob=0.2), duration=1.0, num_envs=16, log_ticks=True)
    s, log = ctrl.stack.safety, ctrl.stack.tick_log
    age = np.stack([r["radio_age"] for r in log])  # (ticks, N)
    tripped = np.stack([r["tripped"] for r in log])
    for i in range(16):
        late = np.nonzero(age[:, i] > 0.030 + 1e-9)[0]
        first_trip = np.nonzero(tripped[:, i])[0]
        if len(late):
            assert first_trip[0] == late[0] and s.reason_names()[i] == "radio"
        else:
            assert len(first_trip) == 0
    assert 0 < s.tripped.sum() < 16  # 0.2^3 per packet: some of 16 environments in 1 s, not all
