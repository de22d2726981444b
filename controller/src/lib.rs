//! The MPC: OCP and RA-OCP assembly, SQP, QP backends, real-time iteration.
