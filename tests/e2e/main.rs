//! End-to-end tests: the `nerve` executable run as a user runs it.

mod harness;
mod run;
mod sim;
mod sweep;
