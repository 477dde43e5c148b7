//! Every bad configuration is refused at start with exit code 2 and a message naming the
//! key (and the value where there is one), by `controller`, by `plant-emu` and by `turret run`.

use std::process::Command;
use std::time::Duration;
use turret_tests::*;

struct Case {
    name: &'static str,
    toml: &'static str,
    /// Extra command-line arguments instead of (or on top of) the file, per binary kind.
    cli: Option<(&'static [&'static str], &'static [&'static str])>,
    /// Text the message must contain: the key, and the value where the rule has one.
    must_name: &'static [&'static str],
    /// Which binaries the case applies to.
    controller: bool,
    plant: bool,
}

const CASES: &[Case] = &[
    Case {
        name: "unknown key",
        toml: "[controller]\ngama = 3.0\n",
        cli: None,
        must_name: &["gama"],
        controller: true,
        plant: true,
    },
    Case {
        name: "wrong type",
        toml: "[controller]\ngamma = \"big\"\n",
        cli: None,
        must_name: &["gamma"],
        controller: true,
        plant: true,
    },
    Case {
        name: "lambda_cap T >= 1",
        toml: "[controller]\nlambda_cap_per_s = 1000.0\n",
        cli: None,
        must_name: &["controller.lambda_cap_per_s", "1000"],
        controller: true,
        plant: true,
    },
    Case {
        name: "non-Hurwitz (a, b)",
        toml: "[controller]\na = [0.0, 1.0]\nb = [-1.0, 2.0]\n",
        cli: None,
        must_name: &["controller.a[0]", "Hurwitz"],
        controller: true,
        plant: true,
    },
    Case {
        name: "controller CPU that does not exist",
        toml: "[rt]\ncontroller_cpu = 64\n",
        cli: None,
        must_name: &["rt.controller_cpu", "64"],
        controller: true,
        plant: false,
    },
    Case {
        name: "plant CPU that does not exist",
        toml: "[rt]\nplant_cpu = 64\n",
        cli: None,
        must_name: &["rt.plant_cpu", "64"],
        controller: false,
        plant: true,
    },
    Case {
        name: "priority out of range",
        toml: "[rt]\ncontroller_priority = 120\n",
        cli: None,
        must_name: &["rt.controller_priority", "120"],
        controller: true,
        plant: true,
    },
    Case {
        name: "period not whole microseconds",
        toml: "[rt]\nperiod_ns = 1000500\n",
        cli: None,
        must_name: &["rt.period_ns", "1000500"],
        controller: true,
        plant: true,
    },
    Case {
        name: "unknown [truth] key",
        toml: "[truth]\nm3_kg = 1.0\n",
        cli: None,
        must_name: &["truth.m3_kg"],
        controller: true,
        plant: true,
    },
    Case {
        name: "invalid [truth] value",
        toml: "[truth]\nm2_kg = -5.0\n",
        cli: None,
        must_name: &["truth.m2_kg", "-5"],
        controller: true,
        plant: true,
    },
    Case {
        name: "negative timing-fault probability",
        toml: "[scenario.timing]\nlate_command_prob = -0.5\n",
        cli: None,
        must_name: &["scenario.timing.late_command_prob", "-0.5"],
        controller: true,
        plant: true,
    },
    Case {
        name: "duration zero (file)",
        toml: "[run]\nduration_s = 0.0\n",
        cli: None,
        must_name: &["run.duration_s"],
        controller: true,
        plant: true,
    },
    Case {
        name: "duration negative (command line)",
        toml: "",
        cli: Some((&["--duration-s=-1"], &["--duration=-1"])),
        must_name: &["run.duration_s", "-1"],
        controller: true,
        plant: true,
    },
];

/// The problems with one refusal, in words (empty if it is right).
fn check(who: &str, case: &Case, out: &Finished, line_prefix: Option<&str>) -> Vec<String> {
    let msg = &out.stderr;
    let mut bad = Vec::new();
    if out.code() != Some(2) {
        bad.push(format!("{who}, {}: expected exit 2, got {}; stderr:\n{msg}", case.name, out.status));
    }
    for needle in case.must_name {
        if !msg.contains(needle) {
            bad.push(format!("{who}, {}: the message should name `{needle}`:\n{msg}", case.name));
        }
    }
    if let Some(p) = line_prefix
        && !msg.lines().all(|l| l.starts_with(p))
    {
        bad.push(format!("{who}, {}: every stderr line should start with `{p}`:\n{msg}", case.name));
    }
    bad
}

#[test]
fn every_bad_configuration_is_refused_naming_the_key() {
    // A binary that wrongly accepted a case would start an RT process: hold the RT lock meanwhile.
    let _rt = rt_lock();
    let tmp = TempDir::new("refusals");
    let timeout = Duration::from_secs(15);
    let mut failures = Vec::new();
    for (i, case) in CASES.iter().enumerate() {
        let prefix = unique_prefix(&format!("refusal-{i}"));
        // The prefix goes on the command line so the case's own [rt] table stays the only one in the file.
        let cfg = tmp.write_config(&format!("case{i}.toml"), case.toml);

        for (bin_name, applies, line_prefix) in
            [("controller", case.controller, "controller:"), ("plant-emu", case.plant, "plant-emu:")]
        {
            if !applies {
                continue;
            }
            let mut a = RtArgs::new(&tmp.subdir(&format!("case{i}-{bin_name}")), &prefix);
            a.config = Some(cfg.clone());
            if let Some((bin_cli, _)) = case.cli {
                a.extra = bin_cli.iter().map(|s| s.to_string()).collect();
            }
            let cmd = a.command(&bin(bin_name));
            let out = run_to_end(&format!("case{i}-{bin_name}"), cmd, tmp.path(), timeout);
            failures.extend(check(bin_name, case, &out, Some(line_prefix)));
        }

        let mut cmd = Command::new(turret_bin());
        cmd.args(["run", "--no-plots", "--config"]).arg(&cfg).arg("--out").arg(tmp.join(format!("case{i}-run")));
        if let Some((_, run_cli)) = case.cli {
            cmd.args(run_cli);
        }
        let out = run_to_end(&format!("case{i}-turret"), cmd, tmp.path(), timeout);
        failures.extend(check("turret run", case, &out, None));
        if tmp.join(format!("case{i}-run")).join("trace.csv").exists() {
            failures.push(format!("turret run, {}: a refused configuration must not start a run", case.name));
        }
    }
    assert!(failures.is_empty(), "{} refusal problem(s):\n\n{}", failures.len(), failures.join("\n\n"));
}
