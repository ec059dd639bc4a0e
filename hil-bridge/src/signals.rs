//! Signal maps.
