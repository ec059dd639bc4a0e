//! UDP link.
