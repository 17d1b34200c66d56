//! learn crate.
