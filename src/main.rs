fn main() {
    limit_malloc_arenas();
    std::process::exit(spinrate::cli::main());
}

/// At most two glibc malloc arenas. The engine spreads work over short-lived threads, and
/// glibc gives each one an arena that keeps what it frees: a long-running service or
/// benchmark then holds far more memory than one measurement needs (measured on the DGBP
/// bench: 305 MiB peak with the default, 262 MiB with two; one clip alone needs ~250 MiB).
fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only changes allocator parameters; it is called before any other
        // thread exists.
        let accepted = unsafe { libc::mallopt(libc::M_ARENA_MAX, 2) };
        debug_assert_eq!(accepted, 1, "glibc accepts M_ARENA_MAX");
    }
}
