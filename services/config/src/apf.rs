//! The  section.
