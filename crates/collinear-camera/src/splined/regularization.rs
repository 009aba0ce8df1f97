//! Regulariser (placeholder).
