//! The `quadform` binary: a thin shell over the library (see `cli`).

fn main() -> std::process::ExitCode {
    quadform::cli::main()
}
