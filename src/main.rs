fn main() -> std::process::ExitCode {
    asv::cli::main(std::env::args_os())
}
