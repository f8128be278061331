//! dapf-runtime
