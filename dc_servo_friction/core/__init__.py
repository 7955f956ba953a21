"""Pure numerical core: models, controllers, references and the offline engine (never imports rclpy)."""
