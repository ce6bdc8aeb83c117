//! fit stage.
