//! The crate's error type: every failure is a message naming the file, device or key.

pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;
