//! `grasp`: the user-facing command line (see [`grasp_coordinator::cli`]).

fn main() -> std::process::ExitCode {
    grasp_coordinator::cli::main()
}
