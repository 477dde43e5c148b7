//! A full disk never stalls the RT thread or ends the run. Both processes write into a
//! 256 KiB tmpfs that the controller's trace fills within a second or so; both must run to their end and exit
//! 0, the controller's status must name the write failure and count the unwritten rows as lost, and the trace
//! must be intact up to where the disk filled.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use turret_telemetry::{TRACE_HEADER, TraceRow};
use turret_tests::*;

/// A small tmpfs mounted for the test's life, unmounted on drop.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path) -> Result<SmallDisk, String> {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
            .arg(dir)
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(SmallDisk(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_drops_and_counts_records_and_the_run_goes_on_to_its_end() {
    let _rt = rt_lock();
    let tmp = TempDir::new("disk-full");
    let disk = match SmallDisk::mount(&tmp.join("disk")) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("\n\n*** SKIPPED disk_full: cannot mount a small tmpfs ({e}); run as root to test it ***\n\n");
            return;
        }
    };
    let prefix = unique_prefix("disk-full");
    let mut p_args = RtArgs::new(&disk.0.join("plant"), &prefix);
    p_args.duration_s = Some(4.0);
    let mut c_args = RtArgs::new(&disk.0.join("controller"), &prefix);
    c_args.duration_s = Some(4.0);
    for a in [&p_args, &c_args] {
        std::fs::create_dir_all(&a.out).unwrap();
    }
    // Their stderr off the full disk: a failing stderr would make a print panic, which is not under test.
    let mut plant = Proc::spawn("plant-emu", p_args.command(&plant_bin()), tmp.path());
    let mut controller = Proc::spawn("controller", c_args.command(&controller_bin()), tmp.path());
    controller.expect_exit(Duration::from_secs(60), 0);
    plant.expect_exit(Duration::from_secs(30), 0);

    let status = read_status(&c_args.out, "controller");
    assert_eq!(status.exit, "completed", "controller stderr:\n{}", controller.stderr());
    let write_error =
        status.faults.iter().find(|f| f.kind == "write_error" && f.detail.starts_with("trace.csv")).unwrap_or_else(
            || panic!("no write_error naming trace.csv in {:#?}\nstderr:\n{}", status.faults, controller.stderr()),
        );
    assert!(write_error.detail.contains("No space left on device"), "{}", write_error.detail);
    let lost = status.counter("lost_records");
    assert!(lost > 0, "nothing counted lost: {:?}", status.counters);
    // Lost to the disk, told apart from lost to a full ring: the writer drained the ring to the end, so all of
    // them are the writer's, and the total is the sum of the two.
    let (ring_full, write_failed) = (status.counter("lost_ring_full"), status.counter("lost_write_failed"));
    assert!(write_failed > 0, "the disk's losses are not in lost_write_failed: {:?}", status.counters);
    assert_eq!(ring_full + write_failed, lost, "lost_records is not their total: {:?}", status.counters);
    // The run went on: every cycle ran (4 s at 1 kHz), far more than the disk could hold.
    assert!(status.cycles >= 3000, "{} cycles", status.cycles);
    let plant_status = read_status(&p_args.out, "plant");
    assert_eq!(plant_status.exit, "completed", "plant stderr:\n{}", plant.stderr());

    // The trace up to the failure: the header, then consecutive whole rows from cycle 0; only the last line
    // may be cut short by the full disk.
    let text = std::fs::read_to_string(c_args.out.join("trace.csv")).unwrap();
    let mut lines: Vec<&str> = text.split_inclusive('\n').collect();
    assert_eq!(lines.first().map(|l| l.trim_end()), Some(TRACE_HEADER));
    if lines.last().is_some_and(|l| !l.ends_with('\n')) {
        lines.pop();
    }
    let rows: Vec<TraceRow> = lines[1..]
        .iter()
        .enumerate()
        .map(|(i, l)| TraceRow::parse_csv(l.trim_end()).unwrap_or_else(|e| panic!("trace line {}: {e}", i + 2)))
        .collect();
    assert!(!rows.is_empty(), "no trace row written before the disk filled");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.cycle, i as u64, "trace rows not consecutive at line {}", i + 2);
    }
    assert!((rows.len() as u64) < status.cycles, "the trace holds every cycle: the disk never filled?");
    // Every cycle is either whole in the trace or counted lost (the cut row and the dropped buffer among them).
    assert_eq!(rows.len() as u64 + lost, status.cycles, "{} rows + {lost} lost", rows.len());
    eprintln!(
        "disk_full: {} of {} cycles in the trace, {lost} lost ({write_failed} not written, {ring_full} ring full); {}: {}",
        rows.len(),
        status.cycles,
        write_error.kind,
        write_error.detail
    );
}
