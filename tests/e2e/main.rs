//! End-to-end tests: the `nerve` executable run as a user runs it.

mod harness;
mod ops;
mod run;
mod sim;
mod sweep;
