//! `grasp`: the user-facing command line (see [`grasp_cli`]).

fn main() -> std::process::ExitCode {
    grasp_cli::main()
}
