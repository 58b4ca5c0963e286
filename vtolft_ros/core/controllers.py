# SPDX-License-Identifier: Apache-2.0
"""Controller factory: the same constructors serve the in-process loop and the ROS 2 nodes.

- ``proposed``: force command (11) + dynamics estimator (12)-(14); torque (24) + estimator (25)-(27).
- ``nonsingular``: the same laws without estimator (the paper's Case I baseline).
- ``observer``: the same laws with the nonlinear disturbance observer (gains L_p, L_a) in place of
  the dynamics estimator (the paper's Section 5 baseline).
- ``pid``: the PX4-style cascade (vtolft_ros.core.pid).
"""

from __future__ import annotations

from ..errors import ConfigError
from .attitude_control import ProposedAttitudeController
from .estimator import DynamicsEstimator3
from .observer import DisturbanceObserver3
from .params import CONTROLLERS, Params
from .pid import PidAttitudeController, PidPositionController
from .position_control import ProposedPositionController


def _check(name: str):
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


def make_position_controller(name: str, params: Params):
    _check(name)
    dt = 1.0 / params.position.rate_hz
    if name == "pid":
        return PidPositionController(params.vehicle, params.pid, dt)
    est: DynamicsEstimator3 | DisturbanceObserver3 | None
    if name == "nonsingular" or not params.position.estimator:
        est = None
    elif name == "observer":
        est = DisturbanceObserver3(params.observer.l_p, dt)
    else:
        est = DynamicsEstimator3(params.position.alpha_p, dt)
    return ProposedPositionController(params.vehicle, params.position, est)


def make_attitude_controller(name: str, params: Params):
    _check(name)
    dt = 1.0 / params.attitude.rate_hz
    if name == "pid":
        return PidAttitudeController(params.vehicle, params.pid, dt)
    est: DynamicsEstimator3 | DisturbanceObserver3 | None
    if name == "nonsingular" or not params.attitude.estimator:
        est = None
    elif name == "observer":
        est = DisturbanceObserver3(params.observer.l_a, dt)
    else:
        est = DynamicsEstimator3(params.attitude.alpha_a, dt)
    return ProposedAttitudeController(params.vehicle, params.attitude, est)
