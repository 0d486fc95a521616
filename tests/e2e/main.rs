//! End-to-end tests: the `nerve` executable run as a user runs it.

mod bench;
mod clients;
mod commands;
mod drives;
mod harness;
mod longrun;
mod notify;
mod ops;
mod recording;
mod run;
mod safety;
mod sim;
mod sweep;
