"""Bag analysis: the paper's metrics, fault-phase metrics, figures and reports (no rclpy needed)."""
