//! The `splatbake` command line. Exit codes: 0 ok, 1 failure, 2 usage error.

mod cli;

fn main() {
    std::process::exit(cli::run());
}
