//! polar stage.
