//! mpc crate.
