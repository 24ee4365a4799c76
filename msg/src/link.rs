//! Link-loss model (being written).
