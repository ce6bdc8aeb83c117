fn main() {
    limit_malloc_arenas();
    std::process::exit(spinrate::cli::main());
}

/// At most two glibc malloc arenas. glibc gives each thread that allocates (the decoder's,
/// the shared pool's, the service's workers) an arena that keeps what it frees: a
/// long-running service or benchmark then holds far more memory than one measurement needs
/// (measured on the DGBP bench before frames were streamed: 305 MiB peak with the default,
/// 262 MiB with two).
fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; it is called before any other
        // thread exists.
        let accepted = unsafe { libc::mallopt(libc::M_ARENA_MAX, 2) };
        debug_assert_eq!(accepted, 1, "glibc accepts M_ARENA_MAX");
    }
}
