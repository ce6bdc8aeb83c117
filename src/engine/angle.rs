//! angle stage.
