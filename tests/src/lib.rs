//! End-to-end tests of softarm live in `tests/`; this crate has no library code.
