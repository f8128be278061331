//! dapf-scene
