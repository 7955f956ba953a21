"""dc_servo_friction: DC servo drive with LuGre friction and non-model-based friction compensation.

Implements, runs and checks the method of Dumitriu, Culea, Nichita and Munteanu, "Non-conventional
method for friction compensation in DC drive position tracking": a DC drive with LuGre friction
(eqs. 1-4), its no-load reference model (eqs. 5, 8), a P controller with gain scheduling (eq. 11),
a first-order filter (eq. 6), a causal motor inverse (eq. 7) and the compensation
u_comp = u_hat_A - u_A0 (eqs. 9-10).

`dc_servo_friction.core` and `dc_servo_friction.analysis` never import rclpy.
"""

__version__ = "0.1.0"
