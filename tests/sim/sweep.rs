//! `turret sweep` (the robustness campaign) - determinism over seeds, --jobs and shards, reproducers that `turret sim`
//! replays exactly, refusals of bad sweep files, and divergence as a row. Small campaigns (tens of
//! scenarios, 1 s each) so the suite stays fast; no timing is asserted.

use std::path::Path;
use std::process::Command;
use std::time::Duration;
use turret_tests::*;

const TIMEOUT: Duration = Duration::from_secs(300);

fn sweep(tmp: &TempDir, name: &str, extra: &[&str]) -> (Finished, std::path::PathBuf) {
    let out = tmp.join(name);
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "--count", "24", "--duration", "1", "--settle-s", "0.5", "--no-plots"])
        .args(extra)
        .arg("--out")
        .arg(&out);
    (run_to_end(name, cmd, tmp.path(), TIMEOUT), out)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn ok(f: &Finished, what: &str) {
    assert_eq!(f.code(), Some(0), "{what} failed:\n{}{}", f.stdout, f.stderr);
}

#[test]
fn same_seed_and_any_jobs_give_the_same_rows_and_shards_merge_to_the_whole() {
    let tmp = TempDir::new("sweep-determinism");
    let (a, dir_a) = sweep(&tmp, "a", &["--seed", "7", "--jobs", "1"]);
    ok(&a, "sweep --jobs 1");
    for law in ["arc", "arc-freeze", "lqr", "arc-sat"] {
        assert!(a.stdout.contains(&format!("sweep: {law}: ")), "{}", a.stdout);
    }
    assert!(a.stdout.contains("feasible scenarios bounded"), "{}", a.stdout);
    let (b, dir_b) = sweep(&tmp, "b", &["--seed", "7", "--jobs", "2"]);
    ok(&b, "sweep --jobs 2");
    let csv = read(&dir_a.join("sweep.csv"));
    // One row per scenario and law, by id then in the campaign's law order.
    assert_eq!(csv.lines().count(), 1 + 24 * 4, "{csv}");
    let laws: Vec<&str> = csv.lines().skip(1).take(4).map(|l| l.split(',').nth(1).unwrap()).collect();
    assert_eq!(laws, ["arc", "arc-freeze", "lqr", "arc-sat"]);
    assert_eq!(csv, read(&dir_b.join("sweep.csv")), "--jobs 1 and --jobs 2 differ");
    assert_eq!(read(&dir_a.join("summary.json")), read(&dir_b.join("summary.json")));
    let (c, dir_c) = sweep(&tmp, "c", &["--seed", "7", "--jobs", "2"]);
    ok(&c, "sweep again");
    assert_eq!(csv, read(&dir_c.join("sweep.csv")), "the same seed twice differs");
    let (d, dir_d) = sweep(&tmp, "d", &["--seed", "8"]);
    ok(&d, "sweep --seed 8");
    assert_ne!(csv, read(&dir_d.join("sweep.csv")), "another seed drew the same scenarios");

    let mut shards = Vec::new();
    for i in 0..3 {
        let (s, dir) = sweep(&tmp, &format!("shard{i}"), &["--seed", "7", "--shard", &format!("{i}/3")]);
        ok(&s, "sweep --shard");
        assert_eq!(read(&dir.join("sweep.csv")).lines().count(), 1 + 8 * 4, "shard {i} holds 8 of 24, 4 laws");
        shards.push(dir);
    }
    let merged = tmp.join("merged");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "merge"]).args(&shards).arg("--no-plots").arg("--out").arg(&merged);
    ok(&run_to_end("merge", cmd, tmp.path(), TIMEOUT), "sweep merge");
    for f in ["sweep.csv", "summary.json", "campaign.json"] {
        assert_eq!(read(&merged.join(f)), read(&dir_a.join(f)), "merged {f} differs from the unsharded run");
    }
    let list = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d.join("scenarios")).unwrap().map(|e| e.unwrap().file_name()).collect();
        v.sort();
        v
    };
    assert_eq!(list(&merged), list(&dir_a));

    // Two shards are not the campaign.
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "merge"]).args(&shards[..2]).arg("--out").arg(tmp.join("partial"));
    let partial = run_to_end("merge-partial", cmd, tmp.path(), TIMEOUT);
    assert_eq!(partial.code(), Some(2), "{}", partial.stderr);
    assert!(partial.stderr.contains("missing"), "{}", partial.stderr);
}

/// The worst scenario's written config, through `turret sim --config FILE` and nothing else, gives back its
/// sweep.csv row: the same figures, as the same text.
#[test]
fn a_worst_scenarios_config_reproduces_its_row_through_turret_sim() {
    let tmp = TempDir::new("sweep-repro");
    let (s, dir) = sweep(&tmp, "campaign", &["--worst", "2"]);
    ok(&s, "sweep");
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    assert_eq!(summary["per_law"][0]["law"].as_str(), Some("arc"));
    let worst = &summary["per_law"][0]["worst"][0];
    let id = worst["id"].as_u64().unwrap();
    let file = dir.join(worst["config"].as_str().unwrap());
    let sim_out = tmp.join("replay");
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sim", "--config"]).arg(&file).arg("--out").arg(&sim_out);
    let sim = run_to_end("replay", cmd, tmp.path(), TIMEOUT);
    // A diverged scenario exits 1 in turret sim, and still writes its metrics.
    assert!(matches!(sim.code(), Some(0 | 1)), "{}", sim.stderr);
    // metrics.json is one `"key": value` per line; values are compared as Rust parses them (exactly),
    // since serde_json's default float parser is not round-trip exact.
    let metrics = read(&sim_out.join("metrics.json"));

    let csv = read(&dir.join("sweep.csv"));
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|f| f[0] == id.to_string() && f[1] == "arc")
        .unwrap();
    let field = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    let mut compared = 0;
    for line in metrics.lines().map(str::trim).filter(|l| l.starts_with('"')) {
        let (key, value) = line.split_once(':').unwrap();
        let (key, value) = (key.trim_matches('"'), value.trim().trim_end_matches(',').trim_matches('"'));
        let want = field(key);
        match (value.parse::<f64>(), want.parse::<f64>()) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.to_bits(), b.to_bits(), "scenario {id}: `{key}` {value} vs sweep.csv {want}")
            }
            _ => assert_eq!(if value == "null" { "" } else { value }, want, "scenario {id}: `{key}`"),
        }
        compared += 1;
    }
    assert!(compared >= 20, "only {compared} figures compared");
    // And its feasibility.json is the row's verdict from the physics (the same function on the same file).
    let physics = read(&sim_out.join("feasibility.json"));
    let value_of = |key: &str| -> &str {
        let line = physics.lines().map(str::trim).find(|l| l.starts_with(&format!("\"{key}\":"))).unwrap();
        line.split_once(':').unwrap().1.trim().trim_end_matches(',').trim_matches('"')
    };
    for key in ["feasible", "infeasible_reason", "feasible_margin"] {
        assert_eq!(value_of(key), field(key), "scenario {id}: `{key}`");
    }
    // (null: never, written "inf" in the csv.)
    let t_min: f64 = Some(value_of("t_min_s")).filter(|v| *v != "null").map_or(f64::INFINITY, |v| v.parse().unwrap());
    assert_eq!(t_min.to_bits(), field("t_min_s").parse::<f64>().unwrap().to_bits(), "scenario {id}: t_min_s");
}

/// `turret sweep scenario ID --law LAW` writes what the campaign writes as scenarios/scenario-ID-LAW.toml, byte
/// for byte, without running the campaign: for a worst one (which the campaign wrote) and for a bounded one
/// (which it did not). An id beyond the campaign, a law it does not know and an existing file are usage errors.
#[test]
fn one_scenario_s_reproducer_is_what_the_campaign_writes() {
    let tmp = TempDir::new("sweep-one-scenario");
    let campaign = ["--count", "24", "--duration", "1", "--settle-s", "0.5"];
    let (s, dir) = sweep(&tmp, "campaign", &["--worst", "2", "--laws", "arc,arc-sat"]);
    ok(&s, "sweep");
    let one = |id: &str, law: &str, out: &Path, extra: &[&str]| {
        let mut cmd = Command::new(turret_bin());
        cmd.args(["sweep", "scenario", id, "--law", law]).args(campaign).args(extra).arg("--out").arg(out);
        run_to_end("sweep-scenario", cmd, tmp.path(), TIMEOUT)
    };
    let written: Vec<_> = std::fs::read_dir(dir.join("scenarios")).unwrap().map(|e| e.unwrap().path()).collect();
    assert!(!written.is_empty());
    for file in &written {
        // scenario-000017-arc-sat.toml
        let name = file.file_stem().unwrap().to_str().unwrap().strip_prefix("scenario-").unwrap().to_string();
        let (id, law) = name.split_once('-').unwrap();
        let out = tmp.join(format!("one-{name}.toml"));
        let done = one(id.trim_start_matches('0').max("0"), law, &out, &[]);
        ok(&done, "sweep scenario");
        assert!(done.stdout.contains(&format!("law {law}: outcome ")), "{}", done.stdout);
        assert_eq!(read(&out), read(file), "{name}");
    }
    // A scenario the campaign wrote no reproducer for: its row says bounded, and so does the header.
    let csv = read(&dir.join("sweep.csv"));
    let bounded = csv.lines().skip(1).find(|l| {
        let f: Vec<&str> = l.split(',').collect();
        f[1] == "arc-sat"
            && l.contains(",bounded,")
            && !dir.join(format!("scenarios/scenario-{:0>6}-arc-sat.toml", f[0])).exists()
    });
    let line = bounded.expect("an arc-sat row bounded, with no reproducer written");
    let id = line.split(',').next().unwrap();
    let out = tmp.join("bounded.toml");
    ok(&one(id, "arc-sat", &out, &[]), "sweep scenario (bounded)");
    assert!(read(&out).starts_with(&format!("# Scenario {id} of the turret sweep campaign")), "{}", read(&out));
    assert!(read(&out).lines().next().unwrap().contains("outcome bounded"), "{}", read(&out));
    // The file exists now: refused without --overwrite, replaced with it.
    let again = one(id, "arc-sat", &out, &[]);
    assert_eq!(again.code(), Some(2), "{}", again.stderr);
    assert!(again.stderr.contains("--overwrite"), "{}", again.stderr);
    ok(&one(id, "arc-sat", &out, &["--overwrite"]), "sweep scenario --overwrite");
    let beyond = one("24", "arc", &tmp.join("x.toml"), &[]);
    assert_eq!(beyond.code(), Some(2), "{}", beyond.stderr);
    assert!(beyond.stderr.contains("scenario 24") && beyond.stderr.contains("0 to 23"), "{}", beyond.stderr);
    let unknown = one("3", "pid", &tmp.join("x.toml"), &[]);
    assert_eq!(unknown.code(), Some(2), "{}", unknown.stderr);
    assert!(unknown.stderr.contains("pid"), "{}", unknown.stderr);
    assert!(!tmp.join("x.toml").exists(), "nothing written for a refused request");
}

#[test]
fn bad_sweep_files_are_refused_and_a_diverging_scenario_is_a_row() {
    let tmp = TempDir::new("sweep-refusals");
    let default = Command::new(turret_bin()).args(["sweep", "--print-default"]).output().unwrap();
    assert!(default.status.success());
    let text = String::from_utf8(default.stdout).unwrap();
    for (edit, with, key) in [
        ("[draw]\n", "[draw]\nmass_spread = 0.1\n", "draw.mass_spread"),
        ("road_freq_rad_s = [0.2, 5.0]", "road_freq_rad_s = [5.0, 0.2]", "draw.road_freq_rad_s"),
        ("drop_state_prob = [0.0, 0.02]", "drop_state_prob = [-0.2, 0.02]", "draw.drop_state_prob"),
    ] {
        assert!(text.contains(edit), "{edit}");
        let path = tmp.write_config(&format!("{}.toml", key.replace('.', "-")), &text.replace(edit, with));
        let mut cmd = Command::new(turret_bin());
        cmd.args(["sweep", "--config"]).arg(&path).arg("--out").arg(tmp.join("never"));
        let f = run_to_end(key, cmd, tmp.path(), TIMEOUT);
        assert_eq!(f.code(), Some(2), "{key}: {}", f.stderr);
        assert!(f.stderr.contains(key), "{key} not named: {}", f.stderr);
        assert!(!tmp.join("never").join("sweep.csv").exists());
    }
    // A law the campaign does not know is a usage error naming the key and the laws it knows.
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "--laws", "arc,arc-paper", "--out"]).arg(tmp.join("never"));
    let f = run_to_end("bad-law", cmd, tmp.path(), TIMEOUT);
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("campaign.laws") && f.stderr.contains("arc-freeze"), "{}", f.stderr);
    // Initial angles beyond controller.max_abs_angle_rad (1000 rad) for part of the scenarios: the law
    // refuses the state at t = 0, and the scenario is a diverged row among the others.
    let path = tmp.write_config(
        "diverging.toml",
        &text.replace("theta_hat0_rad = [-10.0, 10.0]", "theta_hat0_rad = [0.0, 2000.0]"),
    );
    let (f, dir) = sweep(&tmp, "diverging", &["--config", path.to_str().unwrap()]);
    ok(&f, "sweep with diverging scenarios");
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    let diverged = summary["per_law"][0]["diverged"].as_u64().unwrap();
    assert!(diverged > 0 && diverged < 24, "{summary}");
    assert_eq!(summary["scenarios"].as_u64(), Some(24));
    assert_eq!(summary["per_law"][0]["scenarios"].as_u64(), Some(24));
    let csv = read(&dir.join("sweep.csv"));
    assert!(csv.lines().any(|l| l.contains(",diverged,") && l.contains("plant state")), "{csv}");
}

fn merge_cmd(shards: &[std::path::PathBuf], out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(turret_bin());
    cmd.args(["sweep", "merge"]).args(shards).args(extra).arg("--out").arg(out);
    cmd
}

/// A merge into a directory that holds a campaign is refused; --overwrite replaces what a merge writes and
/// leaves the rest; shards run with --no-plots merge without plots unless --plots.
#[test]
fn merging_over_a_campaign_is_refused_and_overwrite_touches_only_what_a_merge_writes() {
    let tmp = TempDir::new("sweep-merge-hygiene");
    let (whole, whole_dir) = sweep(&tmp, "whole", &["--seed", "3"]);
    ok(&whole, "sweep");
    let mut shards = Vec::new();
    for i in 0..2 {
        let (s, dir) = sweep(&tmp, &format!("shard{i}"), &["--seed", "3", "--shard", &format!("{i}/2")]);
        ok(&s, "sweep --shard");
        shards.push(dir);
    }
    let out = tmp.join("merged");
    ok(&run_to_end("merge", merge_cmd(&shards, &out, &[]), tmp.path(), TIMEOUT), "merge");
    assert!(!out.join("plots").exists(), "shards run with --no-plots merged with plots");
    assert_eq!(read(&out.join("sweep.csv")), read(&whole_dir.join("sweep.csv")));

    // Into the same directory again, or into another campaign's: refused, nothing touched.
    std::fs::create_dir_all(out.join("plots")).unwrap();
    std::fs::write(out.join("plots/stale.svg"), "old").unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let again = run_to_end("merge-again", merge_cmd(&shards, &out, &[]), tmp.path(), TIMEOUT);
    assert_eq!(again.code(), Some(2), "{}", again.stderr);
    assert!(again.stderr.contains("already holds a campaign"), "{}", again.stderr);
    assert!(out.join("plots/stale.svg").exists());
    let into_whole = run_to_end("merge-into-whole", merge_cmd(&shards, &whole_dir, &[]), tmp.path(), TIMEOUT);
    assert_eq!(into_whole.code(), Some(2), "{}", into_whole.stderr);
    let into_shard =
        run_to_end("merge-into-shard", merge_cmd(&shards, &shards[0], &["--overwrite"]), tmp.path(), TIMEOUT);
    assert_eq!(into_shard.code(), Some(2), "{}", into_shard.stderr);
    assert!(into_shard.stderr.contains("is one of the shards"), "{}", into_shard.stderr);

    let over = run_to_end("merge-overwrite", merge_cmd(&shards, &out, &["--overwrite"]), tmp.path(), TIMEOUT);
    ok(&over, "merge --overwrite");
    assert!(!out.join("plots").exists(), "--overwrite left the old plots/");
    assert_eq!(read(&out.join("notes.txt")), "mine", "--overwrite removed a file a merge does not write");
    for f in ["sweep.csv", "summary.json", "campaign.json"] {
        assert_eq!(read(&out.join(f)), read(&whole_dir.join(f)), "{f}");
    }
    let plotted = tmp.join("plotted");
    ok(&run_to_end("merge-plots", merge_cmd(&shards, &plotted, &["--plots"]), tmp.path(), TIMEOUT), "merge --plots");
    assert!(plotted.join("plots/hist_S_e_arc.svg").exists(), "--plots drew nothing");
}

/// A run killed mid-campaign (here: its sweep.csv cut in the middle of a row, its summary gone) resumes when
/// rerun: the rows it has are kept, the rest run, and the result is the uninterrupted run's. A directory
/// holding another campaign is refused.
#[test]
fn a_killed_run_resumes_where_it_stopped_and_another_campaign_is_refused() {
    let tmp = TempDir::new("sweep-resume");
    let (whole, whole_dir) = sweep(&tmp, "whole", &["--seed", "5", "--shard", "1/2"]);
    ok(&whole, "sweep");
    let csv = read(&whole_dir.join("sweep.csv"));
    let (partial, partial_dir) = sweep(&tmp, "partial", &["--seed", "5", "--shard", "1/2"]);
    ok(&partial, "sweep");
    // Five whole rows (units: a scenario with a law) and part of the sixth, as a SIGKILL between two writes
    // leaves it.
    let cut: usize = csv.match_indices('\n').nth(5).unwrap().0 + 1 + 17;
    std::fs::write(partial_dir.join("sweep.csv"), &csv[..cut]).unwrap();
    std::fs::remove_file(partial_dir.join("summary.json")).unwrap();
    let (resumed, _) = sweep(&tmp, "partial", &["--seed", "5", "--shard", "1/2"]);
    ok(&resumed, "sweep resumed");
    assert!(resumed.stderr.contains("resuming") && resumed.stderr.contains("5 of 48"), "{}", resumed.stderr);
    let throughput: serde_json::Value = serde_json::from_str(&read(&partial_dir.join("throughput.json"))).unwrap();
    // 12 scenarios with 4 laws each, 5 closed loops kept: 43 run again.
    assert_eq!(throughput["scenarios"].as_u64(), Some(43), "{throughput}");
    assert_eq!(read(&partial_dir.join("sweep.csv")), csv, "the resumed sweep.csv differs");
    assert_eq!(read(&partial_dir.join("summary.json")), read(&whole_dir.join("summary.json")));

    let (other, _) = sweep(&tmp, "partial", &["--seed", "6", "--shard", "1/2"]);
    assert_eq!(other.code(), Some(2), "{}", other.stderr);
    assert!(other.stderr.contains("holds another campaign"), "{}", other.stderr);
    assert_eq!(read(&partial_dir.join("sweep.csv")), csv, "a refused run touched sweep.csv");
}
