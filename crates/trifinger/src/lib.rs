//! trifinger crate.
