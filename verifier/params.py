"""All tunable numbers of the verification method, in one typed place.

Defaults come from the method's papers (ITSC 2018, T-RO 2021 Table I) and the TUM QP planner. Every
field can be overridden with ``dataclasses.replace`` or ``Params.from_dict``.
SI units throughout (m, s, m/s, m/s^2, rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from .errors import ParameterError


@dataclass(frozen=True)
class VehicleParams:
    """Ego vehicle: footprint, three-circle approximation (Sec. V-B, Fig. 5) and motion limits."""

    length: float = 4.5
    width: float = 2.0
    wheelbase: float = 3.0          # distance l between the first (rear axle) and third (front axle) circle
    circle_radius: float = 1.3      # r of the three covering circles
    a_max: float = 8.0              # friction-circle limit |a| (lon and lat combined), eq. 17
    a_lon_min: float = -8.0         # hardest braking, eq. 10
    a_lon_max: float = 3.0
    jerk_min: float = -15.0
    jerk_max: float = 15.0
    v_max: float = 40.0             # top speed; also the upper end of the secant approximation (eq. 25)
    kappa_max: float = 0.2          # steering limit |kappa|, eq. 17
    kappa_dot_max: float = 0.2      # |d kappa / dt|
    kappa_ddot_max: float = 2.0     # |d^2 kappa / dt^2| (the lateral input)
    # first-order lags of the actuators (verifier.actuation): how the measured acceleration and curvature
    # follow a commanded change. Defaults: the simulated vehicle of hil_sim; set them for the real one
    accel_lag: float = 0.15         # [s] time constant of the longitudinal acceleration (0: none)
    curvature_lag: float = 0.10     # [s] time constant of the curvature (steering)

    @property
    def rear_overhang(self) -> float:
        """Distance from the rear bumper to the rear axle (the reference point)."""
        return 0.5 * (self.length - self.wheelbase)

    @property
    def center_offset(self) -> float:
        """D_cor: rear axle -> centre of the footprint (Sec. V-C, eq. 19)."""
        return 0.5 * self.length - self.rear_overhang

    @property
    def circumscribing_radius(self) -> float:
        """R_lon: smallest circle around the footprint, centred at its centre (Sec. IV)."""
        return math.hypot(0.5 * self.length, 0.5 * self.width)

    @property
    def section_half_length(self) -> float:
        """Half the length of the footprint's part each circle covers (rear overhang, wheelbase halves, front
        overhang)."""
        front_overhang = self.length - self.rear_overhang - self.wheelbase
        return max(0.25 * self.wheelbase, self.rear_overhang, front_overhang)

    def lateral_extent(self, psi_max: float) -> float:
        """How far across the path the footprint's part around a circle centre reaches at a heading of at most
        ``psi_max`` to the path: w/2 cos psi + h |sin psi| <= w/2 + h sin(psi_max), never more than the
        circle (the circle model is exact at any heading; the parts are narrower at small ones)."""
        psi = min(abs(psi_max), 0.5 * math.pi)
        return min(self.circle_radius, 0.5 * self.width + self.section_half_length * math.sin(psi))

    @property
    def front_reach(self) -> float:
        """Longitudinal extent ahead of the centre covered by the collision model (circles and R_lon)."""
        return max(self.circumscribing_radius, 0.5 * self.wheelbase + self.circle_radius)

    def validate(self) -> None:
        _positive(self, "length", "width", "wheelbase", "circle_radius", "a_max", "a_lon_max", "jerk_max",
                  "v_max", "kappa_max", "kappa_dot_max", "kappa_ddot_max")
        if self.a_lon_min >= 0 or self.jerk_min >= 0:
            raise ParameterError("vehicle.a_lon_min and vehicle.jerk_min must be negative")
        if self.wheelbase >= self.length:
            raise ParameterError("vehicle.wheelbase must be shorter than vehicle.length")
        # the three circles must cover the rectangle: each covers a section of length l/2
        if math.hypot(self.section_half_length, 0.5 * self.width) > self.circle_radius + 1e-9:
            raise ParameterError("vehicle.circle_radius too small: the three circles do not cover the footprint")
        if abs(self.a_lon_min) > self.a_max:
            raise ParameterError("vehicle.a_lon_min exceeds the friction limit vehicle.a_max")
        for name in ("accel_lag", "curvature_lag"):
            lag = getattr(self, name)
            if not (math.isfinite(lag) and 0.0 <= lag <= 2.0):
                raise ParameterError(f"vehicle.{name} must be a number of seconds in [0, 2]")


@dataclass(frozen=True)
class ClassLimits:
    """Legal-behaviour limits of one class of traffic participant (SPOT, Althoff & Magdici 2016)."""

    a_max: float                    # |a| <= a_max
    v_switch: float                 # engine-power switching speed v_s (inf: none)
    speeding_factor: float          # v_max = speed_limit * (1 + factor)
    v_max_absolute: float           # cap when no lane speed limit applies
    lane_following: bool            # True: M1 ∩ M2 along lanes; False: M1 only


@dataclass(frozen=True)
class PredictionParams:
    """Set-based prediction (Sec. II Def. 2) assumptions and discretisation."""

    vehicle: ClassLimits = ClassLimits(a_max=8.0, v_switch=7.32, speeding_factor=0.2,
                                       v_max_absolute=60.0, lane_following=True)
    bicycle: ClassLimits = ClassLimits(a_max=4.0, v_switch=math.inf, speeding_factor=0.2,
                                       v_max_absolute=15.0, lane_following=True)
    unknown: ClassLimits = ClassLimits(a_max=8.0, v_switch=7.32, speeding_factor=0.2,
                                       v_max_absolute=60.0, lane_following=False)
    pedestrian_a_max: float = 0.6
    pedestrian_v_max: float = 2.0
    pedestrian_radius: float = 0.4      # body radius added to the reachable disc
    others_use_shoulder: bool = False   # legal behaviour: others do not change onto the shoulder
    heading_tolerance: float = 0.5 * math.pi  # |yaw - lane heading| beyond this: not following that lane
    # a vehicle whose centre is in no lane but this close to one's edge is on it: recorded maps draw adjacent
    # lanes centimetres apart, and a car on the line between them is in traffic, not off the road
    lane_edge_tolerance: float = 0.3
    frame_margin: float = 0.05          # added to every curvilinear box (polyline/linearisation error)
    # every occupancy grows by these along s and across d for the ego's tracking error (Sec. III: the
    # vehicle follows the verified trajectory up to a bounded error). 0 = exact tracking, as the paper's
    # experiments assume; set them per vehicle (systemd/fsgw.toml: 0.4 / 0.2 for the simulated vehicle's
    # measured error, README "Tracking margins")
    tracking_margin_lon: float = 0.0
    tracking_margin_lat: float = 0.0
    # rule 2 (verifier/cut_in.py): a lane change into the ego's lane must leave the ego its safe distance,
    # eq. 4 with this reaction time (the gateway's: perception latency 50 ms, a cycle 50 ms, the hand-over
    # 100 ms and the braking ramp at the jerk limit, ~0.27 s) and the ego's hardest braking
    cut_in_reaction_time: float = 0.5
    # rule BESIDE: a vehicle partly in the ego's lane beside it goes no deeper than this past where it is
    # (the measurement noise of its footprint's edge)
    beside_tolerance: float = 0.05
    beside_lateral_speed: float = 0.3   # [m/s] towards the ego's lane faster than lane keeping: changing now

    def validate(self) -> None:
        for name in ("vehicle", "bicycle", "unknown"):
            lim: ClassLimits = getattr(self, name)
            if not (lim.a_max > 0 and lim.v_switch > 0 and lim.speeding_factor >= 0 and lim.v_max_absolute > 0):
                raise ParameterError(f"prediction.{name}: limits must be positive")
        _positive(self, "pedestrian_a_max", "pedestrian_v_max", "pedestrian_radius")
        _positive(self, "cut_in_reaction_time")
        for name in ("frame_margin", "tracking_margin_lon", "tracking_margin_lat", "beside_tolerance",
                     "beside_lateral_speed", "lane_edge_tolerance"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise ParameterError(f"prediction.{name} must be a finite number >= 0")


@dataclass(frozen=True)
class FailSafeParams:
    """Fail-safe planning (Sec. V), invariably safe sets (Sec. IV) and the verification loop (Sec. III)."""

    dt: float = 0.1                 # time step of prediction and QPs
    horizon: float = 5.0            # fail-safe horizon t_fs
    max_intended_duration: float = 5.0   # longer intended trajectories are verified on this prefix
    min_time_to_react: float = 0.1  # hand-over time: cycle period + computation (Sec. III)
    delta_brake: float = 0.3        # braking reaction time, eq. 2-4
    delta_steer: float = 0.3        # steering reaction time, eq. 5
    a_brake_obstacle: float = 8.0   # |a_s,max,b| assumed for other vehicles in eq. 4 (>= |a_ego|)
    a_lat_evasive: float = 6.0      # a_d,max in eq. 5 (lateral acceleration of an evasive manoeuvre)
    terminal_evasive: bool = False  # also accept S2 (eq. 24) at the horizon; off: beyond the horizon the
                                    # executor only brakes, which S1 (eq. 26) guarantees
    secant_count: int = 8           # h secants of the piecewise-linear safe distance, eq. 25
    # longitudinal comfort slacks (eq. 11-12)
    a_lim1: float = -5.0
    a_lim2: float = -6.0
    w_a: float = 1.0
    w_j: float = 2.0
    w_slack1: float = 10.0          # linear cost on slack 1
    w_slack2: float = 10.0          # quadratic cost on slack 2
    w_v: float = 0.1                # small cost on v^2: prefers slowing down in a fail-safe and gives the QP
                                    # curvature in v (ADMM converges ~3x faster); not in eq. 12
    # lateral weights (eq. 18)
    w_d: float = 1.0
    w_theta: float = 0.1
    w_kappa: float = 40.0
    w_kappa_dot: float = 20.0
    w_kappa_ddot: float = 1.0
    # largest violation of a QP row accepted in a solution, in the row's own units: positions and speeds
    # (below prediction.frame_margin, so still sound), and in the lateral QP headings and curvatures
    # (1e-3 1/m is 0.4 m/s^2 of lateral acceleration at 20 m/s; its answers are active-set polished to
    # ~1e-8 anyway)
    residual_tolerance: float = 0.02            # [m], [m/s], [m/s^2]
    residual_tolerance_heading: float = 2e-3    # [rad]
    residual_tolerance_curvature: float = 1e-3  # [1/m], [1/m/s], [1/m/s^2]
    precheck_margin: float = 0.3    # a fail-safe must clear its bounds by this much under full braking
    # |heading to the path| the braking manoeuvre keeps (its lateral QP's bound, or the start's if larger):
    # across the path its footprint then reaches w/2 + h sin(this) beside each circle centre, not the circle's
    # radius (VehicleParams.lateral_extent), so it fits beside traffic in the lanes next to it
    brake_heading_limit: float = 0.12   # [rad]
    # the intended trajectory must start at the measured ego state (Sec. III: it is executed from there);
    # the verified plan is only as good as the vehicle's ability to follow it from where it really is
    start_tolerance_pos: float = 0.5     # [m] intended point 0 vs ego position
    start_tolerance_speed: float = 0.5   # [m/s]
    start_tolerance_yaw: float = 0.05    # [rad] a heading the vehicle is not on turns into lateral error
    # the fields of an intended trajectory must describe one motion (verifier.consistency): over each step
    # the speed implied by the positions, the acceleration implied by the speeds and the heading change
    # implied by the curvature lie between the values at the step's two ends, within these (they cover the
    # CAN signals' resolution and linear resampling)
    kinematic_tolerance_speed: float = 0.3     # [m/s]
    kinematic_tolerance_accel: float = 0.3     # [m/s^2]; also the slack of the acceleration limits
    kinematic_tolerance_heading: float = 0.01  # [rad]
    # work bounds of the time-to-react search (each planning attempt is up to two QP pairs): they bound
    # the verification's tail for a real-time cycle; fewer probes only make t_TTR coarser (earlier), never
    # unsafe
    max_evasive_probes: int = 3          # bisection steps for a later evasive start than the braking one
    max_step_back: int = 3               # earlier starts tried when the full plan at the chosen one fails

    @property
    def steps(self) -> int:
        """N: number of fail-safe steps."""
        return int(round(self.horizon / self.dt))

    def validate(self) -> None:
        _positive(self, "dt", "horizon", "max_intended_duration", "delta_brake", "delta_steer", "brake_heading_limit",
                  "a_brake_obstacle", "a_lat_evasive", "residual_tolerance",
                  "residual_tolerance_heading", "residual_tolerance_curvature", "kinematic_tolerance_speed",
                  "kinematic_tolerance_accel", "kinematic_tolerance_heading")
        if self.min_time_to_react < 0:
            raise ParameterError("failsafe.min_time_to_react must be >= 0")
        if self.max_evasive_probes < 0 or self.max_step_back < 1:
            raise ParameterError("failsafe.max_evasive_probes must be >= 0 and failsafe.max_step_back >= 1")
        if self.secant_count < 1:
            raise ParameterError("failsafe.secant_count must be >= 1")
        if not (self.a_lim2 < self.a_lim1 < 0):
            raise ParameterError("failsafe: need a_lim2 < a_lim1 < 0 (eq. 11)")
        if abs(self.horizon / self.dt - self.steps) > 1e-6 or self.steps < 5:
            raise ParameterError("failsafe.horizon must be a multiple (>= 5) of failsafe.dt")


@dataclass(frozen=True)
class SolverParams:
    """How the two QPs are solved (OSQP, the active-set polish, time limits and when a QP is skipped for its
    closed-form profile): they change the cost and the time-to-react found, never what counts as safe."""

    osqp_eps_abs: float = 1e-4
    osqp_eps_rel: float = 1e-4
    osqp_max_iter: int = 2000
    polish_after: int = 100         # both QPs: ADMM iterations before the active-set polish (qp/polish.py);
                                    # without a certificate ADMM goes on (2x, 4x, ... as many, a polish
                                    # after each) up to osqp_max_iter and the time limit
    osqp_time_limit: float = 0.005  # seconds per solve: bounds the tail; a failed solve is "no trajectory"
    osqp_time_limit_brake: float = 0.002  # braking has a closed-form fallback: spend less on its QP
    evasive_qp_min_clearance: float = 6.0  # [m] the same for the evasive manoeuvres' longitudinal QP (their
                                         # closed-form profiles are the fallback): of 234 recorded feasible
                                         # bench problems, 43 of the 71 that ADMM did not solve in 5 ms lay below
                                         # 6 m, none of the 163 it solved
    osqp_time_limit_after_fail: float = 0.0    # an evasive manoeuvre whose longitudinal QP just failed gets
    lon_fail_memory: int = 10            # this limit for its next lon_fail_memory solves (a problem that did not
                                         # converge in 5 ms rarely does one step later; its closed-form profile
                                         # stays the fallback), 2, 4, 8 times as many after further failures
                                         # at the full limit; a success restores the full limit. 0: no QP in
                                         # that stretch (bench: at 1 ms, 8 of 75 such solves converged; the
                                         # same verdicts on 960 scenes without them)
    brake_qp_min_clearance: float = 2.0   # [m] below this clearance of the full-braking profile (the width of
                                    # the braking QP's feasible set), the comfort QP is skipped and the
                                    # full-braking profile is the fail-safe: ADMM needed > 5000 iterations on
                                    # 140 of the 147 bench problems below 2 m, a few hundred above

    def validate(self) -> None:
        _positive(self, "osqp_time_limit", "osqp_eps_abs", "osqp_eps_rel")
        if not (math.isfinite(self.osqp_time_limit_after_fail) and self.osqp_time_limit_after_fail >= 0):
            raise ParameterError("solver.osqp_time_limit_after_fail must be >= 0 (0: no QP while backing off)")
        if self.lon_fail_memory < 0:
            raise ParameterError("solver.lon_fail_memory must be >= 0 (0: always the full time limit)")
        if self.brake_qp_min_clearance < 0 or self.evasive_qp_min_clearance < 0:
            raise ParameterError("solver.brake_qp_min_clearance and evasive_qp_min_clearance must be >= 0")
        if self.osqp_max_iter < 1 or self.polish_after < 0:
            raise ParameterError("solver.osqp_max_iter must be >= 1 and solver.polish_after >= 0 "
                                 "(0: no active-set polish)")


@dataclass(frozen=True)
class Params:
    """Everything the verifier needs besides the map."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    prediction: PredictionParams = field(default_factory=PredictionParams)
    failsafe: FailSafeParams = field(default_factory=FailSafeParams)
    solver: SolverParams = field(default_factory=SolverParams)

    def validate(self) -> "Params":
        self.vehicle.validate()
        self.prediction.validate()
        self.failsafe.validate()
        self.solver.validate()
        if self.vehicle.a_lon_min < -self.failsafe.a_brake_obstacle - 1e-9:
            # eq. 2 would switch to case 1; we keep case 1 in safe_distance but the terminal constraint
            # uses case 2, which is only valid under |a_b| >= |a_ego| (Sec. IV).
            raise ParameterError("failsafe.a_brake_obstacle must be >= |vehicle.a_lon_min| (Sec. IV assumption)")
        if self.failsafe.a_lim2 <= self.vehicle.a_lon_min:
            raise ParameterError("failsafe.a_lim2 must be above vehicle.a_lon_min (eq. 11)")
        return self

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> "Params":
        """Overrides from a nested mapping, e.g. {"vehicle": {"length": 5.0}}; unknown keys are errors."""
        base = Params()
        out = {}
        for group in GROUPS:
            sub = data.get(group, {})
            if not isinstance(sub, Mapping):
                raise ParameterError(f"{group}: expected a table")
            current = getattr(base, group)
            known = {f.name: f for f in fields(current)}
            kw = {}
            for key, value in sub.items():
                if key not in known:
                    raise ParameterError(f"{group}.{key}: unknown parameter")
                if isinstance(getattr(current, key), ClassLimits):
                    if not isinstance(value, Mapping):
                        raise ParameterError(f"{group}.{key}: expected a table")
                    try:
                        value = replace(getattr(current, key), **value)
                    except TypeError as exc:
                        raise ParameterError(f"{group}.{key}: {exc}") from exc
                elif isinstance(getattr(current, key), bool):
                    if not isinstance(value, bool):
                        raise ParameterError(f"{group}.{key}: expected true/false")
                elif isinstance(getattr(current, key), (int, float)):
                    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                        raise ParameterError(f"{group}.{key}: expected a finite number, got {value!r}")
                    if isinstance(getattr(current, key), int) and not isinstance(getattr(current, key), bool):
                        if int(value) != value:
                            raise ParameterError(f"{group}.{key}: expected an integer")
                        value = int(value)
                    else:
                        value = float(value)
                kw[key] = value
            out[group] = replace(current, **kw)
        for key in data:
            if key not in GROUPS:
                raise ParameterError(f"{key}: unknown parameter group")
        return Params(**out).validate()


GROUPS = ("vehicle", "prediction", "failsafe", "solver")


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ParameterError(f"{type(obj).__name__}.{name} must be a positive finite number, got {value!r}")
