//! File layout of the training pairs (13 inputs → 15 outputs) shared by the simulator (writer) and
//! the trainer (reader). Filled in by the trainer issue.
