//! Conversion of the controller's plan to the fixed-size `shared_types::Plan` message that
//! the actuator bridge reads (in-process in the lock-step runner, over iceoryx2 in the stack).

use shared_types::{Header, N_NODES_MAX, PlanStatus as WireStatus, Source};

use crate::qp::QpStatus;
use crate::rti::{Plan, PlanStatus};

/// Why a plan cannot be written to a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("the plan has {nodes} nodes, more than a message carries ({N_NODES_MAX})")]
    TooManyNodes { nodes: usize },
    #[error("there is no plan yet")]
    Empty,
}

/// The message status of a plan.
pub fn wire_status(plan: &Plan) -> Option<WireStatus> {
    Some(match plan.status {
        PlanStatus::Empty => return None,
        PlanStatus::Converged => WireStatus::Converged,
        PlanStatus::Updated => WireStatus::IterationLimit,
        PlanStatus::HeldInvalidState => WireStatus::InvalidState,
        PlanStatus::HeldQpFailed if plan.qp_status == QpStatus::PrimalInfeasible => {
            WireStatus::Infeasible
        }
        PlanStatus::HeldQpFailed => WireStatus::QpFailed,
    })
}

/// Fill `out` from `plan`. `state_seq`/`ins_stamp_ns` name the state the trajectory was
/// computed from (for a held plan: the state of the last fresh plan). Allocation-free.
pub fn write_plan(
    plan: &Plan,
    seq: u64,
    stamp_ns: u64,
    state_seq: u64,
    ins_stamp_ns: u64,
    lap: u32,
    out: &mut shared_types::Plan,
) -> Result<(), WireError> {
    let status = wire_status(plan).ok_or(WireError::Empty)?;
    let n = plan.u.len();
    if n > N_NODES_MAX {
        return Err(WireError::TooManyNodes { nodes: n });
    }
    out.header = Header::new(Source::Controller, seq, stamp_ns);
    out.state_seq = state_seq;
    out.ins_stamp_ns = ins_stamp_ns;
    out.s0_m = plan.s0;
    out.ds_m = plan.ds;
    out.solve_ns = plan.times.solve_ns;
    out.prepare_ns = plan.times.linearize_ns;
    out.feedback_ns = plan.tick_ns;
    out.n_nodes = n as u32;
    out.lap = lap;
    out.qp_iterations = plan.qp_iterations;
    out.status = status as u8;
    out.flags = if plan.feedback {
        shared_types::plan_flags::FEEDBACK
    } else {
        0
    };
    out.reserved = [0; 2];
    for k in 0..N_NODES_MAX {
        out.controls[k] = if k < n { plan.u[k] } else { [0.0; 3] };
        out.states[k] = if k < n { plan.x[k] } else { [0.0; 8] };
    }
    Ok(())
}
