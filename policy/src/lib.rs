//! Networks and learners: MLPs with hand-checked backpropagation, Adam, OU noise, the replay
//! buffer, and the HMAAC, MAAC and REINFORCE learners; weights in safetensors. Pure: no I/O apart
//! from checkpoint files.
//!
//! # Layout
//!
//! Empty for now: the policy/learners issue fills it.
