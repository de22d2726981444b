//! The MPC of ramp: assembly of the nominal and risk-averse optimal control problems into a
//! structured QP (`ocp`), the QP backends (`qp`), sequential quadratic programming (`sqp`) and
//! the reference it plans against (`reference`).

pub mod analysis;
pub mod block8;
pub mod dense;
pub mod lqr;
pub mod ocp;
pub mod planner;
pub mod prediction;
pub mod process;
pub mod qp;
pub mod racing_line;
pub mod reference;
pub mod risk;
pub mod rti;
pub mod settings;
pub mod spec;
pub mod sqp;
pub mod wire;
pub mod worker;
