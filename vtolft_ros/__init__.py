# SPDX-License-Identifier: Apache-2.0
"""vtolft_ros: dynamics-estimator based robust fault-tolerant control for VTOL UAVs (ROS 2 Jazzy).

Implements Xu, Ahn et al., "Dynamics estimator based robust fault-tolerant control for VTOL UAVs
trajectory tracking" (Mech. Syst. Signal Process., 2021). The pure control/plant core lives in
:mod:`vtolft_ros.core` (no ROS imports); ROS 2 nodes, recording and orchestration wrap it.
"""

__version__ = "0.1.0"

import os as _os

if _os.environ.get("VTOLFT_MEMTRACE"):   # memory probe of long runs (vtolft_ros.memtrace)
    from .memtrace import start_from_env as _start_memtrace
    _start_memtrace()
