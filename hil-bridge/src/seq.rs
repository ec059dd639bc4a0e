//! Sequence tracking.
