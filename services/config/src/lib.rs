//! The typed schema of dapf's TOML configuration.

pub mod apf;
