# SPDX-License-Identifier: Apache-2.0
"""Studies on top of the core: the paper's tables re-run (``vtolft reproduce``) and the fault-tolerance
envelope (``vtolft sweep``). No rclpy needed except to write bags (``vtolft_ros.bag.sim_bag``)."""
