fn main() {
    std::process::exit(spinrate::cli::main());
}
