//! dapf-apf
