//! estimate stage.
