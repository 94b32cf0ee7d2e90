//! The subcommands: the imperative shell around the pure core. Each reads its inputs,
//! calls the library, writes its outputs and reports progress; none holds control logic.

pub mod agent;
pub mod bench;
pub mod check;
pub mod fly;
pub mod key;
pub mod sim;
pub mod simulate;
pub mod sweep;
pub mod view;
