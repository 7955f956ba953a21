"""Thin rclpy adapters over the numerical core, one executable per node."""
