"""Offline analysis of recorded runs: bag I/O, metrics and plots (never imports rclpy)."""
