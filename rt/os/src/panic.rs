//! A panic anywhere in a real-time process ends the process at once, as `panic = "abort"` does. The release
//! profile unwinds, so that `cargo test --release` reuses the binaries' build of every dependency instead of
//! compiling the graph a second time; this hook keeps the process-death semantics the RT design relies on.
//! Without it, a panic on a helper thread (writer, peer watcher, watchdog) would end that thread alone and
//! leave the loop running unguarded, and a panic on the loop thread would run destructors on its way out. The
//! peer sees the death as any other crash (its life lock is released by the kernel).

/// Installs the hook: the default report (message, location, backtrace if asked for), then `abort`.
pub fn abort_on_panic() {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        report(info);
        std::process::abort();
    }));
}

#[cfg(test)]
mod tests {
    use std::process::Command;

    const CHILD: &str = "TURRET_OS_PANIC_CHILD";

    /// Run again as a child process (this test binary, this test only): with the hook installed, a panic on a
    /// helper thread kills the child by SIGABRT before the main thread can go on.
    #[test]
    fn a_panic_on_any_thread_aborts_the_process() {
        if std::env::var_os(CHILD).is_some() {
            super::abort_on_panic();
            let helper = std::thread::spawn(|| panic!("helper thread gives up"));
            let _ = helper.join();
            // Reached only if the panic unwound the helper alone.
            std::process::exit(0);
        }
        let exe = std::env::current_exe().unwrap();
        let out = Command::new(exe)
            .args(["--exact", "panic::tests::a_panic_on_any_thread_aborts_the_process", "--nocapture"])
            .env(CHILD, "1")
            .output()
            .unwrap();
        use std::os::unix::process::ExitStatusExt as _;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.signal(), Some(nix::libc::SIGABRT), "{:?}\n{stderr}", out.status);
        assert!(stderr.contains("helper thread gives up"), "the default report is kept: {stderr}");
    }
}
