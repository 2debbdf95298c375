//! The `psvmark` command: a thin front end over the library.

mod cli;

/// mimalloc keeps freed memory for reuse: inference allocates maps of many megabytes per
/// layer, and with glibc's allocator they came back as fresh pages, faulted in each time
/// (one pass 10-15 % slower once the heap had been through other work, docs/speed.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    cli::run()
}
