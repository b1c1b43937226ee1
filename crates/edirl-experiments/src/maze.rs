//! The maze experiment (being written).
