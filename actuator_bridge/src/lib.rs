//! 1 kHz actuator interpolation of the newest plan.
