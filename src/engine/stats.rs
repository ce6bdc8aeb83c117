//! stats stage.
