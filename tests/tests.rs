//! The integration tests: one binary, one module per subcommand or area.

mod util;

mod adjust;
mod info;
mod mcap_io;
