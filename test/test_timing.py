"""The coordinator's real-time timing policy (core.timing), without ROS: lead, margins, deadlines, clock.

Ticks are stamped exactly on the integer grid (k dt_ns, plus a lead of whole periods), also at the
wall-clock epoch (1.8e9 s), where the old float stamps (k dt rounded to the ns) were off the grid by
up to 256 ns. Also the old float arithmetic of the coordinator node against the new integer one over
a range of ROS times (near 0, long sim-time runs, the wall-clock epoch): the same decisions for every
time not within 3 ns of a decision's threshold (1 us near the epoch, where the old float seconds
resolve only ~240 ns), and the same extrapolated ROS time to the old floats' resolution.
"""

import math

import numpy as np
import pytest

from drone_density_ros.core.timing import (DELIVERY_WALL_S, PUBLISH_RESERVE, ClockEstimate, CommandTiming, ns_to_s, s_to_ns,
                                           whole_periods)

DT = 0.1
MS = 1_000_000          # ns


# -- lead and its growth -----------------------------------------------------------------------------

def test_default_lead_is_two_periods_and_lockstep_has_none():
    assert CommandTiming(DT).lead_s == pytest.approx(0.2)
    assert CommandTiming(DT, command_lead_s=0.35).lead_s == 0.35
    lock = CommandTiming(DT, lockstep=True, command_lead_s=0.35)
    assert lock.lead_s == 0.0
    tick = lock.tick_at(1_500 * MS)
    assert tick.stamp_ns == tick.effective_ns == 1_500 * MS and tick.t_s == 1.5
    assert lock.solve_deadline(tick, s_to_ns(9.0), 0.0) is None and not lock.withheld(tick, s_to_ns(9.0))


def test_lead_grows_one_period_per_report_that_grew_up_to_the_cap():
    timing = CommandTiming(DT)                               # cap: five periods
    assert timing.report_late_commands({'drone_0/sim': 0}) is None
    assert timing.report_late_commands({'drone_0/sim': 2}) == 'grown'
    assert timing.lead_s == pytest.approx(0.3)
    assert timing.report_late_commands({'drone_0/sim': 2, 'drone_1/sim': 0}) is None   # no count grew
    assert timing.report_late_commands({'drone_0/sim': 1}) is None                     # a smaller count is not news
    assert timing.report_late_commands({'drone_1/sim': 1}) == 'grown'
    assert timing.report_late_commands({'drone_1/sim': 4}) == 'grown'
    assert timing.lead_s == pytest.approx(0.5)
    assert timing.report_late_commands({'drone_2/sim': 1}) == 'at_max'
    assert timing.lead_s == pytest.approx(0.5) and timing.late_commands_total == 2 + 4 + 1


def test_lead_cap_from_the_parameter_and_never_below_the_lead():
    timing = CommandTiming(DT, max_command_lead_s=0.3)
    assert timing.report_late_commands({'a': 1}) == 'grown' and timing.lead_s == pytest.approx(0.3)
    assert timing.report_late_commands({'a': 2}) == 'at_max'
    assert CommandTiming(DT, command_lead_s=0.8).max_lead_s == 0.8


def test_margin_grows_with_the_lead_and_is_fixed_from_then_on():
    timing = CommandTiming(DT)
    assert timing.margin_s(4.0) == pytest.approx(0.1)          # 25 ms of wall time at 4x
    timing.report_late_commands({'a': 1}, rate=4.0)
    assert timing.margin_fixed and timing.margin_s(1.0) == pytest.approx(0.2) == timing.margin_s(8.0)
    timing.report_late_commands({'a': 2}, rate=1.0)
    assert timing.margin_s(4.0) == pytest.approx(0.3) and timing.lead_s == pytest.approx(0.4)


# -- margins ---------------------------------------------------------------------------------------

def test_default_margin_half_a_period_at_least_delivery_wall_time_a_quarter_period_short_of_the_lead():
    timing = CommandTiming(DT)
    assert timing.margin_s(1.0) == pytest.approx(0.05)         # half a period
    assert timing.margin_s(2.0) == pytest.approx(0.05)
    assert timing.margin_s(4.0) == pytest.approx(4 * DELIVERY_WALL_S)
    assert timing.margin_s(100.0) == pytest.approx(0.2 - 0.025)   # a quarter period short of the lead
    assert CommandTiming(DT, command_lead_s=0.12).margin_s(1.0) == pytest.approx(0.05)
    assert CommandTiming(DT, command_lead_s=0.07).margin_s(1.0) == pytest.approx(0.045)


def test_fixed_margin_is_as_given_and_must_be_below_the_lead():
    timing = CommandTiming(DT, publish_margin_s=0.03)
    assert timing.margin_s(1.0) == timing.margin_s(4.0) == 0.03
    with pytest.raises(ValueError, match="'publish_margin_s' = 0.2: must be below the command lead"):
        CommandTiming(DT, publish_margin_s=0.2)
    with pytest.raises(ValueError, match=r'command lead \(0.04 s\)'):
        CommandTiming(DT, command_lead_s=0.04)                # the default half period is not below it
    CommandTiming(DT, lockstep=True, publish_margin_s=5.0)    # lock-step: no margin


# -- ticks, deadlines, withholding -------------------------------------------------------------------

@pytest.mark.parametrize('k', [0, 1, 7, 123456, 17_000_000_000])
def test_tick_of_now_at_grid_points(k):
    timing = CommandTiming(DT)
    at = k * 100 * MS
    assert timing.tick_index(at) == k
    assert timing.tick_index(at - 50) == k                    # within 1e-6 periods short of the grid point
    assert timing.tick_index(at - 200) == k - 1
    assert timing.tick_index(at + 100 * MS - 101) == k


def test_a_period_not_a_whole_number_of_nanoseconds_is_rounded_once_and_the_grid_is_its_multiples():
    dt = 1 / 30
    timing = CommandTiming(dt)
    assert timing.dt_ns == 33_333_333
    assert timing.lead_ns == 2 * timing.dt_ns and timing.max_lead_ns == 5 * timing.dt_ns   # whole periods: exact multiples
    assert CommandTiming(dt, command_lead_s=3 * dt).lead_ns == 3 * timing.dt_ns           # not round(0.1 s) = 100 ms
    for k in (1, 30, 3_000_000, 300_000_000, 54_000_000_000):                             # the last one: 1.8e9 s
        tick = timing.tick(k)
        assert tick.stamp_ns == k * 33_333_333 and tick.effective_ns == (k + 2) * 33_333_333
        tol = 33_333_333 // 10**6                                                         # 1e-6 periods: 33 ns
        assert timing.tick_index(tick.stamp_ns) == k and timing.tick_index(tick.stamp_ns - tol) == k
        assert timing.tick_index(tick.stamp_ns - tol - 1) == k - 1
        assert timing.tick_index(tick.stamp_ns + 33_333_333 - tol - 1) == k


def test_tick_stamps_and_effective_time():
    timing = CommandTiming(DT)
    tick = timing.tick(35)
    assert tick.index == 35 and tick.t_s == 3.5 and tick.stamp_ns == 3_500 * MS
    assert tick.effective_s == 3.7 and tick.effective_ns == 3_700 * MS


EPOCH_TICK = 18_000_000_007                    # the tick of ROS time 1_800_000_000.7 s (a wall clock of 2027)


@pytest.mark.parametrize('lead_periods', [2, 3, 5])
def test_ticks_at_the_wall_clock_epoch_are_exact_grid_nanoseconds(lead_periods):
    """Stamps k dt_ns and k dt_ns + lead_ns to the nanosecond at 1.8e9 s, where k dt in float seconds is off the grid."""
    timing = CommandTiming(DT, command_lead_s=lead_periods * DT)
    assert timing.lead_ns == lead_periods * 100 * MS
    off_grid = 0
    for k in range(EPOCH_TICK, EPOCH_TICK + 1000):
        tick = timing.tick(k)
        assert tick.stamp_ns == k * 100 * MS and tick.effective_ns == (k + lead_periods) * 100 * MS
        assert tick.stamp_ns % (100 * MS) == 0 == tick.effective_ns % (100 * MS)
        assert timing.tick_index(tick.stamp_ns) == k == timing.tick_index(tick.stamp_ns + 100 * MS - 101)
        assert tick.t_s == ns_to_s(tick.stamp_ns) and abs(tick.t_s - k * DT) <= 4.8e-7      # the float: for the logs
        off_grid += s_to_ns(k * DT) % (100 * MS) != 0
    assert off_grid >= 300                    # what the float stamps were: 400 of these 1000 off the grid
    assert timing.tick(EPOCH_TICK).stamp_ns == 1_800_000_000_700_000_000
    assert timing.tick_at(1_800_000_000_700_000_000).effective_ns == 1_800_000_000_700_000_000 + lead_periods * 100 * MS


def test_lead_growth_stays_on_the_grid_at_the_epoch():
    timing = CommandTiming(DT)
    for n in range(1, 4):
        assert timing.report_late_commands({'a': n}) == 'grown'
    assert timing.lead_ns == 5 * 100 * MS and timing.report_late_commands({'a': 9}) == 'at_max'
    assert timing.tick(EPOCH_TICK).effective_ns == (EPOCH_TICK + 5) * 100 * MS


def test_seconds_nanoseconds_and_whole_periods():
    assert s_to_ns(1.8e9) == 1_800_000_000 * 10**9 and s_to_ns(0.1) == 100 * MS and s_to_ns(2.5e-9) == 2
    assert ns_to_s(1_800_000_000_700_000_000) == 1_800_000_000.7 and ns_to_s(35 * 100 * MS) == 3.5
    assert whole_periods(0.3, 0.1) == 3 and whole_periods(0.2, 0.1) == 2 and whole_periods(0.35, 0.1) is None
    assert whole_periods(0.0, 0.1) == 0 and whole_periods(2 / 30, 1 / 30) == 2


def test_solve_deadline_the_publication_deadline_or_the_next_slot_less_the_reserve():
    timing = CommandTiming(DT)
    tick = timing.tick(10)                                     # t = 1.0 s, effective 1.2 s, margin 0.05 s
    reserve = PUBLISH_RESERVE * DT
    # at 1x: due min(1.15, 1.1) - 0.015 = 1.085 s of ROS time; now 1.02 s -> 65 ms from perf_now
    assert timing.solve_deadline(tick, 1_020 * MS, 50.0) == pytest.approx(50.0 + 1.1 - reserve - 1.02)
    # a lead of one period and a half: the publication deadline comes first
    short = CommandTiming(DT, command_lead_s=0.12)
    assert short.solve_deadline(short.tick(10), 1_000 * MS, 0.0) == pytest.approx(1.12 - 0.05 - reserve - 1.0)
    # at 4x ROS time runs four times faster than the perf counter
    assert timing.solve_deadline(tick, 1_020 * MS, 0.0, rate=4.0) == pytest.approx((1.1 - reserve - 1.02) / 4)
    assert timing.solve_deadline(tick, 1_200 * MS, 0.0) < 0                  # already past


def test_late_ticks_are_withheld():
    timing = CommandTiming(DT)
    tick = timing.tick(10)                                     # publish by 1.15 s (1x), by 1.1 s at 4x
    assert not timing.withheld(tick, 1_149 * MS)
    assert not timing.withheld(tick, 1_150 * MS)
    assert timing.withheld(tick, 1_150 * MS + 2)
    assert timing.withheld(tick, 1_101 * MS, rate=4.0) and not timing.withheld(tick, 1_099 * MS, rate=4.0)


# -- the clock -------------------------------------------------------------------------------------

EPOCH = 1_765_000_000 * 1_000_000_000        # a system time of 2025 [ns]


def test_clock_extrapolates_at_the_fitted_rate():
    clock = ClockEstimate()
    for k in range(100):                        # /clock every 5 ms of wall time at 4x, from 10 s of ROS time
        clock.add(EPOCH + k * 5 * MS, 10_000 * MS + k * 20 * MS)
    last = EPOCH + 99 * 5 * MS
    assert clock.now_ns(last + 10 * MS) == 10_000 * MS + 99 * 20 * MS + 40 * MS
    assert clock.rate == pytest.approx(4.0)


def test_clock_held_before_start_is_ignored():
    clock = ClockEstimate()
    for k in range(50):                         # held at 0 for 0.5 s (the start-up wait)
        clock.add(EPOCH + k * 10 * MS, 0)
    assert clock.now_ns(EPOCH + 600 * MS) == 0 and clock.rate == 1.0     # no running sample: the held time
    clock.add(EPOCH + 500 * MS, 10 * MS)
    assert clock.now_ns(EPOCH + 600 * MS) == 10 * MS                      # one running sample: no rate yet
    clock.add(EPOCH + 510 * MS, 30 * MS)
    assert clock.rate == pytest.approx(1.0)                               # not refitted before asked
    assert clock.now_ns(EPOCH + 520 * MS) == 50 * MS and clock.rate == pytest.approx(2.0)   # 2x, the held ones left out


def test_clock_with_fewer_than_two_samples_has_no_estimate():
    clock = ClockEstimate()
    assert clock.now_ns(EPOCH) is None
    clock.add(EPOCH, 5 * MS)
    assert clock.now_ns(EPOCH + MS) is None


def test_clock_fit_window_and_sample_buffer():
    clock = ClockEstimate(window_s=5.0, max_samples=2000)
    for k in range(2500):                       # 1x for 4 s, then 3x: the fit sees the last 5 s only
        w = k * 4 * MS
        clock.add(EPOCH + w, w if k < 1000 else 4_000 * MS + 3 * (w - 4_000 * MS))
    assert len(clock.samples) == 1500
    assert clock.now_ns(EPOCH + 2499 * 4 * MS) is not None and clock.rate == pytest.approx(3.0)


# -- old arithmetic against the new ------------------------------------------------------------------

def old_margin(lead, dt, rate, fixed=None):
    """The coordinator's margin before core.timing (the default, or the fixed value)."""
    return fixed if fixed is not None else min(max(0.5 * dt, DELIVERY_WALL_S * rate), lead - 0.25 * dt)


def old_stamp_ns(t):
    """common.s_to_stamp before core.timing, as integer nanoseconds."""
    ns = int(round(t * 1e9))
    return (ns // 1_000_000_000) * 1_000_000_000 + ns % 1_000_000_000


def old_clock_now(seen, now_s, wall_now_s):
    """Coordinator.ros_now_s before core.timing: seen = (system time [s], ROS time [s])."""
    if len(seen) < 2:
        return now_s
    w = np.array([c[0] for c in seen])
    t = np.array([c[1] for c in seen])
    keep = (w >= w[-1] - 5.0) & (t > t.min())
    w, t = w[keep], t[keep]
    if len(w) < 2 or w[-1] - w[0] <= 0 or t[-1] <= t[0]:
        t_last, w_last, rate = (float(t[-1]) if len(t) else 0.0, None, 0.0)
    else:
        rate = float((t[-1] - t[0]) / (w[-1] - w[0]))
        t_last, w_last = float(t[-1]), float(w[-1])
    return max(now_s, t_last if w_last is None else t_last + rate * (wall_now_s - w_last))


RANGES = [(0, 0.0), (1, 3_600.0), (2, 1_000_000.0), (3, 1.7e9), (4, 1.8e9)]      # ROS time [s] around which to test
NEAR_EPOCH = 1e8                                                                   # from here float seconds are coarse


@pytest.mark.parametrize('case,base', RANGES)
@pytest.mark.parametrize('lead_periods', [2, 3, 5])
def test_old_and_new_give_the_same_stamps_ticks_and_decisions(case, base, lead_periods):
    rng = np.random.default_rng(case * 10 + lead_periods)
    timing = CommandTiming(DT, command_lead_s=lead_periods * DT)
    lead = timing.lead_s
    # instants are taken this far [ns] from a decision's threshold: more than the old float seconds resolve there
    guard = 1000 if base >= NEAR_EPOCH else 3
    k0 = int(base / DT)
    for k in list(range(k0, k0 + 300)) + [int(x) for x in rng.integers(k0, k0 + 10**7, 300)]:
        # stamps: exact grid nanoseconds; the old float expression rounded to the nanosecond agrees below the epoch
        t = k * DT
        tick = timing.tick(k)
        assert tick.stamp_ns == k * 100 * MS and tick.effective_ns == (k + lead_periods) * 100 * MS
        if base < NEAR_EPOCH:
            assert tick.stamp_ns == old_stamp_ns(t) and tick.effective_ns == old_stamp_ns(t + lead)
        # tick of now around the exact grid point k dt: on it, within the tolerance short of it (1e-6 periods =
        # 100 ns), just beyond the tolerance, after it, just before the next one, and at random
        edge = k * 100 * MS
        offsets = [-2000, guard, 37 * MS, 100 * MS - guard] + ([0, -40, -150] if base < NEAR_EPOCH else [])
        for now_ns in [edge + o for o in offsets] + [edge + int(rng.integers(guard, 100 * MS - guard))]:
            assert timing.tick_index(now_ns) == math.floor(now_ns * 1e-9 / DT + 1e-6), (k, now_ns - edge)
        for rate in (1.0, 2.0, 4.0):
            # withheld: either side of the publication deadline
            margin = old_margin(lead, DT, rate)
            threshold = tick.effective_ns - s_to_ns(margin)
            for now_ns in (threshold - guard, threshold + guard, threshold - 30 * MS, threshold + 7 * MS):
                old = now_ns * 1e-9 > (t + lead) - margin + 1e-9
                assert timing.withheld(tick, now_ns, rate) == old, (k, rate, now_ns - threshold)
            # the solve deadline: the same instant of the perf counter, to the old floats' resolution
            now_ns = edge + int(rng.integers(0, 60 * MS))
            due = min(t + lead - margin, t + DT) - PUBLISH_RESERVE * DT
            old_deadline = 1234.5 + (due - now_ns * 1e-9) / rate
            assert timing.solve_deadline(tick, now_ns, 1234.5, rate) == pytest.approx(old_deadline, abs=max(1e-8, guard * 1e-9))


@pytest.mark.parametrize('ros_base', [0.0, 3_600.0, 1.8e9])
@pytest.mark.parametrize('rate', [1.0, 4.0])
def test_old_and_new_clock_extrapolation_agree(ros_base, rate):
    """Samples with system times at the wall-clock epoch; ROS time from 0 (sim time), in a long run, or a
    system-time bag replayed: the extrapolated ROS time agrees to the old arithmetic's own resolution, that of
    float seconds of system time near the epoch (240 ns), scaled by the rate."""
    rng = np.random.default_rng(int(ros_base) + int(rate))
    clock = ClockEstimate()
    seen = []
    wall = EPOCH + int(rng.integers(0, 10**9))
    for k in range(1500):
        wall += 5 * MS + int(rng.integers(-500_000, 500_000))          # jittered publication times
        ros = 0 if k < 100 else s_to_ns(ros_base) + int((k - 100) * 5 * MS * rate)
        clock.add(wall, ros)
        seen.append((wall * 1e-9, ros // 1_000_000_000 + (ros % 1_000_000_000) * 1e-9))
        if len(seen) > 2000:
            del seen[:1000]
        if k % 37 == 0 or k == 1499:
            now_wall = wall + int(rng.integers(0, 80 * MS))
            node_now = ros - 3 * MS                                       # the node's clock, a little behind
            new = clock.now_ns(now_wall)
            new = node_now if new is None else max(node_now, new)
            old = old_clock_now(seen, node_now * 1e-9, now_wall * 1e-9)
            assert abs(new * 1e-9 - old) < (0.5 + rate) * 1e-6, (k, new * 1e-9 - old)
