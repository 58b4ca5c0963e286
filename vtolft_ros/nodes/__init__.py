# SPDX-License-Identifier: Apache-2.0
"""ROS 2 node wrappers: they convert messages, own time and rate, and publish. No control math here."""
