//! The integration tests: one binary, one module per subcommand or area.

mod util;

mod adjust;
mod capture;
mod compare;
mod export;
mod export_vector;
mod features;
mod formats;
mod georef;
mod hostile;
mod info;
mod ingest;
mod layers;
mod mcap_io;
mod outputs;
mod plan;
mod register;
mod register_methods;
mod ros;
mod simulate;
mod unseen;
