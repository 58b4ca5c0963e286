# SPDX-License-Identifier: Apache-2.0
"""Pure core of vtolft_ros: control laws, estimators, mixer, plant, wind, faults, scenarios.

Nothing in this package imports rclpy or message packages; the same code runs in-process (tests,
sweeps, reference runs) and inside the ROS 2 nodes. Vectors are plain tuples of floats (3-vectors
``(x, y, z)``, quaternions scalar-first ``(q0, q1, q2, q3)``): for one vehicle, pure Python is about
8x faster than numpy on 3-vectors.
"""
