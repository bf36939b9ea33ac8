//! truthcart configuration (see the crate README section in the top-level README).
