//! Knot rule (placeholder).
