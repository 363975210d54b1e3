//! The integration tests: one binary, one module per subcommand or area.

mod util;

mod adjust;
mod capture;
mod features;
mod formats;
mod info;
mod mcap_io;
mod register;
mod register_methods;
mod simulate;
