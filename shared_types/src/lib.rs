//! Fixed-size messages exchanged between the processes of ramp.
