//! rectify stage.
