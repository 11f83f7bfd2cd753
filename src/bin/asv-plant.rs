fn main() -> std::process::ExitCode {
    asv::cli::daemon_main("plant")
}
