//! The integration tests: one binary, one module per subcommand or area.

mod util;

mod formats;
mod info;
mod mcap_io;
