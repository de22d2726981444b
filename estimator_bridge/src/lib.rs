//! State-estimate intake: INS samples to path-relative vehicle states.
