# SPDX-License-Identifier: Apache-2.0
"""loop: the three nodes composed in one process on one executor (``vtolft run --composed``).

``ros2 run vtolft_ros loop --ros-args --params-file FILE -r __ns:=/vtol`` runs position_controller,
attitude_controller and plant_simulator, unchanged, in one process (with the diagnostic
fault_estimator beside them): the messages still go through the RMW with the same QoS, but never
cross a process boundary (README, Performance). Node-specific parameters go in per-node sections of
the params file (``/vtol/plant_simulator: ros__parameters: ...``); the ``/**`` section applies to
all. The process ends when the plant's run ends.
"""

from __future__ import annotations

import sys

from .attitude_controller import AttitudeControllerNode
from .common import run_nodes
from .fault_estimator import FaultEstimatorNode
from .plant_simulator import PlantSimulatorNode
from .position_controller import PositionControllerNode


def main(args=None) -> int:
    # the controllers first, so their outputs exist when the plant checks the graph
    return run_nodes([PositionControllerNode, AttitudeControllerNode, FaultEstimatorNode, PlantSimulatorNode], args)


if __name__ == "__main__":
    sys.exit(main())
