//! `turret sweep submit --slurm` and `turret sweep status`: a campaign as a Slurm array job (one task per
//! shard) and a merge job that runs after every task succeeded, submitted so that it cannot be misused:
//! everything is checked before anything is submitted, and the job scripts carry every parameter (the
//! absolute binary path, the campaign file written into the directory, the shard count), nothing taken from
//! the environment they run in.

use super::output::{self, CampaignFile};
use super::{CampaignArgs, load_spec, shard_ids};
use crate::UsageError;
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, clap::Args)]
#[command(long_about = "Submits a campaign to Slurm: writes its sweep file into DIR (DIR/sweep.toml, every \
                        command-line override applied), the array job script (task I runs shard I of N into \
                        DIR/shards/shard-I) and the merge job script (DIR/merged), then submits the array and \
                        the merge with an afterok dependency on it, and prints both job ids. The scripts name \
                        the absolute path of this turret binary (or --turret) and every parameter: run with \
                        --export=NONE, they take nothing from the environment.\n\n\
                        Refused before anything is submitted, naming the problem: a shard count below 1, above \
                        the scenario count or above the cluster's MaxArraySize; a DIR that exists and is not \
                        empty, or whose path #SBATCH lines cannot carry (whitespace, %); --cpus-per-task above \
                        what the partition's nodes have (such a job would pend forever); an unknown partition; \
                        anything `sbatch --test-only` refuses. `turret sweep status DIR` follows the campaign. \
                        A failed shard rerun (sbatch --array=I DIR/slurm/array.sh) resumes where it stopped.")]
#[command(group(clap::ArgGroup::new("scheduler").required(true).args(["slurm", "k8s"])))]
pub struct SubmitArgs {
    /// Submit to Slurm with sbatch.
    #[arg(long)]
    pub slurm: bool,
    /// Write Kubernetes manifests instead (DIR/k8s: an Indexed Job, one pod per shard, and the merge Job to
    /// apply once it completed); nothing is applied.
    #[arg(long)]
    pub k8s: bool,
    /// The container image of the pods (k8s): a pinned tag or a digest, not `latest`.
    #[arg(long, value_name = "IMAGE", required_if_eq("k8s", "true"))]
    pub image: Option<String>,
    /// The PersistentVolumeClaim the shards and the merge share (k8s), mounted at /campaign.
    #[arg(long, value_name = "CLAIM", default_value = "turret-campaign")]
    pub claim: String,
    /// The Jobs' name (k8s): NAME, NAME-merge and the ConfigMap NAME-campaign.
    #[arg(long, value_name = "NAME", default_value = "turret-sweep")]
    pub name: String,
    /// Shards: the array's tasks, 0..N-1.
    #[arg(long, value_name = "N")]
    pub shards: u64,
    #[command(flatten)]
    pub campaign: CampaignArgs,
    /// The campaign directory (created; must not exist or be empty).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Partition (default: the cluster's default partition).
    #[arg(long, value_name = "NAME")]
    pub partition: Option<String>,
    /// CPUs (and sweep threads) per shard (default: the fewest CPUs a node of the partition has).
    #[arg(long, value_name = "C")]
    pub cpus_per_task: Option<u32>,
    /// Time limit of each task and of the merge (Slurm's format, e.g. 30, 2:00:00, 1-00:00:00).
    #[arg(long, value_name = "TIME", default_value = "2:00:00")]
    pub time: String,
    /// The turret binary the nodes run (default: this one, which must be at the same path on the nodes; with
    /// --k8s, its absolute path in the image, default /usr/local/bin/turret).
    #[arg(long, value_name = "PATH")]
    pub turret: Option<PathBuf>,
    /// No plots in the merged campaign.
    #[arg(long)]
    pub no_plots: bool,
    /// Check everything and write the scripts, submit nothing.
    #[arg(long)]
    pub dry_run: bool,
}

#[derive(Debug, clap::Args)]
#[command(long_about = "How far a campaign submitted by `turret sweep submit` is: shards done, running, \
                        pending and failed (from Slurm while it still knows the jobs, and from the shard \
                        directories), the scenarios written, and the merge. Exit 0, or 1 if a shard or the \
                        merge failed.")]
pub struct StatusArgs {
    /// The directory given to `turret sweep submit --out`.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
}

/// What `submit` wrote into DIR/submission.json: what `status` needs.
#[derive(Debug, Serialize, Deserialize)]
struct Submission {
    scheduler: String,
    array_job_id: String,
    merge_job_id: String,
    shards: u64,
    count: u64,
    partition: String,
    cpus_per_task: u32,
    turret: PathBuf,
}

fn usage(m: String) -> anyhow::Error {
    UsageError(m).into()
}

/// Runs a Slurm client command; its stderr becomes the error.
fn slurm(cmd: &str, args: &[&str]) -> anyhow::Result<String> {
    let out = Command::new(cmd).args(args).output().with_context(|| {
        format!("cannot run {cmd}: is this a Slurm login node (Slurm's client commands on PATH, SLURM_CONF)?")
    })?;
    if !out.status.success() {
        bail!(
            "{cmd} {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim().lines().last().unwrap_or("failed")
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Single-quoted for sh.
fn sh(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The partition's nodes and their CPUs, from `sinfo`; the default partition if `want` is `None`.
fn partition_cpus(want: Option<&str>) -> anyhow::Result<(String, Vec<(String, u32)>)> {
    let text = slurm("sinfo", &["-h", "-N", "-o", "%P|%N|%c"])?;
    let mut parts: BTreeMap<String, Vec<(String, u32)>> = BTreeMap::new();
    let mut default = None;
    for line in text.lines() {
        let f: Vec<&str> = line.trim().split('|').collect();
        let [p, node, cpus] = f[..] else { continue };
        let name = p.trim_end_matches('*');
        if p.ends_with('*') {
            default = Some(name.to_string());
        }
        let cpus = cpus.trim_end_matches('+').parse::<u32>().unwrap_or(0);
        parts.entry(name.to_string()).or_default().push((node.to_string(), cpus));
    }
    let name = match want {
        Some(p) => p.to_string(),
        None => default.ok_or_else(|| usage("the cluster has no default partition: give --partition".into()))?,
    };
    let nodes = parts.remove(&name).ok_or_else(|| {
        usage(format!("--partition {name}: no such partition (sinfo shows {:?})", parts.keys().collect::<Vec<_>>()))
    })?;
    Ok((name, nodes))
}

fn max_array_size() -> Option<u64> {
    let text = slurm("scontrol", &["show", "config"]).ok()?;
    text.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == "MaxArraySize").then(|| v.trim().parse().ok())?
    })
}

/// The campaign of `args` and its shard count, checked alike for Slurm and Kubernetes before anything is written.
fn campaign_and_shards(args: &SubmitArgs) -> anyhow::Result<(super::spec::Spec, u64, u64)> {
    let spec = load_spec(&args.campaign)?;
    let count = spec.campaign.count;
    let n = args.shards;
    if n == 0 {
        return Err(usage("--shards 0: must be >= 1".into()));
    }
    if n > count {
        return Err(usage(format!("--shards {n}: more shards than the campaign's {count} scenarios (some empty)")));
    }
    Ok((spec, count, n))
}

pub fn submit(args: &SubmitArgs) -> anyhow::Result<()> {
    if args.k8s {
        return k8s(args);
    }
    let (spec, count, n) = campaign_and_shards(args)?;
    let cwd = std::env::current_dir().context("no current directory")?;
    let dir = cwd.join(&args.out);
    let dir_text = dir.to_str().ok_or_else(|| usage(format!("--out {}: not UTF-8", dir.display())))?.to_string();
    if dir_text.contains(|c: char| c.is_whitespace() || c == '%' || c == '\'') {
        return Err(usage(format!(
            "--out {dir_text}: #SBATCH lines cannot carry whitespace, % or quotes in a path: choose another"
        )));
    }
    if dir.exists() && std::fs::read_dir(&dir).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(usage(format!(
            "--out {dir_text}: exists and is not empty; a submission writes a new campaign directory"
        )));
    }
    let turret = match &args.turret {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("cannot find this turret binary")?,
    };
    let turret = turret.canonicalize().map_err(|e| usage(format!("--turret {}: {e}", turret.display())))?;
    let turret_text = turret.to_str().ok_or_else(|| usage(format!("{}: not UTF-8", turret.display())))?.to_string();

    let (partition, nodes) = partition_cpus(args.partition.as_deref())?;
    let most = nodes.iter().map(|n| n.1).max().unwrap_or(0);
    let fewest = nodes.iter().map(|n| n.1).min().unwrap_or(0);
    let cpus = match args.cpus_per_task {
        Some(0) => return Err(usage("--cpus-per-task 0: must be >= 1".into())),
        Some(c) if c > most => {
            return Err(usage(format!(
                "--cpus-per-task {c}: the nodes of partition {partition} have at most {most} CPUs ({}): the \
                 array would pend forever",
                nodes.iter().map(|(n, c)| format!("{n}: {c}")).collect::<Vec<_>>().join(", ")
            )));
        }
        Some(c) => c,
        None if fewest == 0 => bail!("partition {partition}: sinfo gives no CPU count for its nodes"),
        None => fewest,
    };
    if let Some(max) = max_array_size()
        && n > max
    {
        return Err(usage(format!("--shards {n}: above the cluster's MaxArraySize {max} (array indices 0..{n})")));
    }

    let slurm_dir = dir.join("slurm");
    std::fs::create_dir_all(&slurm_dir).with_context(|| format!("cannot create {}", slurm_dir.display()))?;
    std::fs::create_dir_all(dir.join("shards"))?;
    let sweep_toml = dir.join("sweep.toml");
    std::fs::write(
        &sweep_toml,
        format!(
            "# The campaign `turret sweep submit` submitted ({n} shards), with every command-line override \
             applied.\n{}",
            spec.to_toml_string()
        ),
    )?;
    let common = |name: &str, out: &str, cpus: u32| {
        format!(
            "#SBATCH --job-name={name}\n#SBATCH --partition={partition}\n#SBATCH --cpus-per-task={cpus}\n\
             #SBATCH --time={time}\n#SBATCH --output={dir_text}/slurm/{out}\n#SBATCH --chdir={dir_text}\n\
             #SBATCH --export=NONE\nset -euo pipefail\n",
            time = args.time
        )
    };
    let array = format!(
        "#!/bin/bash\n# Written by `turret sweep submit --slurm`: task I runs shard I of {n} of the campaign in \
         {dir_text}/sweep.toml.\n# Rerun a failed shard with `sbatch --array=I THIS_FILE` (it resumes), then \
         `sbatch {dir_text}/slurm/merge.sh`.\n#SBATCH --array=0-{last}\n{common}\
         i=${{SLURM_ARRAY_TASK_ID:?not an array task: submit with sbatch}}\n\
         if [ \"$i\" -ge {n} ]; then echo \"array task $i: this campaign has shards 0-{last}\" >&2; exit 2; fi\n\
         exec {bin} sweep --config {cfg} --jobs {cpus} --shard \"$i/{n}\" --no-plots --out {shards}\"/shard-$i\"\n",
        last = n - 1,
        common = common("turret-sweep", "shard-%a.out", cpus),
        bin = sh(&turret_text),
        cfg = sh(&format!("{dir_text}/sweep.toml")),
        shards = sh(&format!("{dir_text}/shards")),
    );
    let shard_dirs: Vec<String> = (0..n).map(|i| sh(&format!("{dir_text}/shards/shard-{i}"))).collect();
    let merge = format!(
        "#!/bin/bash\n# Written by `turret sweep submit --slurm`: joins the {n} shards into {dir_text}/merged \
         (after the array succeeded).\n{common}exec {bin} sweep merge --out {merged}{plots} \\\n    {dirs}\n",
        common = common("turret-sweep-merge", "merge.out", 1),
        bin = sh(&turret_text),
        merged = sh(&format!("{dir_text}/merged")),
        plots = if args.no_plots { " --no-plots" } else { " --plots" },
        dirs = shard_dirs.join(" \\\n    "),
    );
    let array_sh = slurm_dir.join("array.sh");
    let merge_sh = slurm_dir.join("merge.sh");
    std::fs::write(&array_sh, array)?;
    std::fs::write(&merge_sh, merge)?;
    let (array_text, merge_text) = (array_sh.to_string_lossy().into_owned(), merge_sh.to_string_lossy().into_owned());
    let (array_text, merge_text) = (array_text.as_str(), merge_text.as_str());
    let refused = |what: &str, e: anyhow::Error| {
        let _ = std::fs::remove_dir_all(&dir);
        usage(format!("{what}: {e:#} (nothing submitted)"))
    };
    slurm("sbatch", &["--test-only", array_text]).map_err(|e| refused("the array job", e))?;
    slurm("sbatch", &["--test-only", merge_text]).map_err(|e| refused("the merge job", e))?;
    if args.dry_run {
        println!("sweep submit: dry run, nothing submitted; the scripts are {array_text} and {merge_text}");
        return Ok(());
    }
    let job_id = |out: String| out.trim().split(';').next().unwrap_or("").to_string();
    let array_id = job_id(slurm("sbatch", &["--parsable", array_text])?);
    let dependency = format!("--dependency=afterok:{array_id}");
    let merge_id = match slurm("sbatch", &["--parsable", dependency.as_str(), "--kill-on-invalid-dep=yes", merge_text])
    {
        Ok(out) => job_id(out),
        Err(e) => {
            let _ = slurm("scancel", &[array_id.as_str()]);
            return Err(e.context(format!("the merge job was refused; array job {array_id} cancelled")));
        }
    };
    let sub = Submission {
        scheduler: "slurm".into(),
        array_job_id: array_id.clone(),
        merge_job_id: merge_id.clone(),
        shards: n,
        count,
        partition: partition.clone(),
        cpus_per_task: cpus,
        turret,
    };
    std::fs::write(dir.join("submission.json"), serde_json::to_string_pretty(&sub)? + "\n")?;
    println!("sweep submit: {count} scenarios in {n} shards -> {dir_text}");
    println!(
        "  array job {array_id} (tasks 0-{}, {cpus} CPUs each, partition {partition}), merge job {merge_id} (after \
         every task succeeded)",
        n - 1
    );
    println!("  follow:  turret sweep status {dir_text}    (or squeue -j {array_id},{merge_id})");
    println!("  logs:    {dir_text}/slurm/shard-I.out, {dir_text}/slurm/merge.out");
    println!("  result:  {dir_text}/merged");
    Ok(())
}

/// A double-quoted YAML scalar (JSON's string syntax is YAML's).
fn q(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn flow(items: &[String]) -> String {
    format!("[{}]", items.iter().map(|s| q(s)).collect::<Vec<_>>().join(", "))
}

/// `submit --k8s`: the manifests of an Indexed Job (pod I runs shard I into the shared claim, the campaign
/// file from a ConfigMap) and of the merge Job, written into DIR/k8s after the same checks as for Slurm.
fn k8s(args: &SubmitArgs) -> anyhow::Result<()> {
    let (spec, count, n) = campaign_and_shards(args)?;
    let image = args.image.as_deref().unwrap_or_default();
    let last = image.rsplit('/').next().unwrap_or(image);
    if !image.contains('@') && (!last.contains(':') || last.ends_with(":latest")) {
        return Err(usage(format!(
            "--image {image}: give a pinned tag or a digest (name:1.2.3, name@sha256:...), not latest: every pod \
             must run the same binary"
        )));
    }
    let name = &args.name;
    let dns_label = |s: &str| {
        !s.is_empty()
            && s.len() <= 52
            && s.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
            && !s.starts_with('-')
            && !s.ends_with('-')
    };
    if !dns_label(name) {
        return Err(usage(format!("--name {name}: must be lowercase letters, digits and '-', at most 52")));
    }
    let turret = args.turret.clone().unwrap_or_else(|| PathBuf::from("/usr/local/bin/turret"));
    let turret = turret.to_str().filter(|t| t.starts_with('/')).ok_or_else(|| {
        usage(format!("--turret {}: with --k8s, the absolute path of turret in the image", turret.display()))
    })?;
    let cpus = match args.cpus_per_task {
        Some(0) => return Err(usage("--cpus-per-task 0: must be >= 1".into())),
        Some(c) => c,
        None => 1,
    };
    let dir = &args.out;
    if dir.exists() && std::fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(usage(format!(
            "--out {}: exists and is not empty; a submission writes a new campaign directory",
            dir.display()
        )));
    }
    let k8s_dir = dir.join("k8s");
    std::fs::create_dir_all(&k8s_dir).with_context(|| format!("cannot create {}", k8s_dir.display()))?;
    let toml: String =
        spec.to_toml_string().lines().map(|l| if l.is_empty() { "\n".into() } else { format!("    {l}\n") }).collect();
    let volumes = format!(
        "      volumes:\n        - name: campaign\n          persistentVolumeClaim: {{ claimName: {} }}\n        - name: \
         spec\n          configMap: {{ name: {} }}\n",
        q(&args.claim),
        q(&format!("{name}-campaign"))
    );
    let mounts = "          volumeMounts:\n            - { name: campaign, mountPath: /campaign }\n            - { \
                  name: spec, mountPath: /spec, readOnly: true }\n";
    let resources = format!(
        "          resources:\n            requests: {{ cpu: \"{cpus}\" }}\n            limits: {{ cpu: \"{cpus}\" }}\n"
    );
    let shard_args: Vec<String> = [
        "sweep",
        "--config",
        "/spec/sweep.toml",
        "--jobs",
        &cpus.to_string(),
        "--shard",
        &format!("$(JOB_COMPLETION_INDEX)/{n}"),
        "--no-plots",
        "--out",
        "/campaign/shards/shard-$(JOB_COMPLETION_INDEX)",
    ]
    .map(str::to_string)
    .to_vec();
    let campaign = format!(
        "# Written by `turret sweep submit --k8s`: {count} scenarios in {n} shards. Pod I runs shard I into the \
         claim {claim};\n# a failed pod is retried and resumes its shard. Apply, wait, then apply merge.yaml:\n\
         #   kubectl apply -f campaign.yaml\n#   kubectl wait --for=condition=complete --timeout=24h job/{name}\n\
         #   kubectl apply -f merge.yaml\n\
         apiVersion: v1\nkind: ConfigMap\nmetadata:\n  name: {cm}\ndata:\n  sweep.toml: |\n{toml}---\n\
         apiVersion: batch/v1\nkind: Job\nmetadata:\n  name: {jname}\nspec:\n  completionMode: Indexed\n  \
         completions: {n}\n  parallelism: {n}\n  backoffLimit: {backoff}\n  template:\n    spec:\n      \
         restartPolicy: Never\n      containers:\n        - name: shard\n          image: {image}\n          \
         command: {command}\n          args: {args}\n{resources}{mounts}{volumes}",
        claim = args.claim,
        cm = q(&format!("{name}-campaign")),
        jname = q(name),
        backoff = n.max(3),
        image = q(image),
        command = flow(&[turret.to_string()]),
        args = flow(&shard_args),
    );
    let mut merge_args: Vec<String> = ["sweep", "merge", "--out", "/campaign/merged"].map(str::to_string).to_vec();
    merge_args.push(if args.no_plots { "--no-plots" } else { "--plots" }.to_string());
    merge_args.extend((0..n).map(|i| format!("/campaign/shards/shard-{i}")));
    let merge = format!(
        "# Written by `turret sweep submit --k8s`: joins the {n} shards of job {name} into /campaign/merged of \
         the claim {claim}.\n# Apply once `kubectl wait --for=condition=complete job/{name}` returned.\n\
         apiVersion: batch/v1\nkind: Job\nmetadata:\n  name: {mname}\nspec:\n  backoffLimit: 0\n  template:\n    \
         spec:\n      restartPolicy: Never\n      containers:\n        - name: merge\n          image: {image}\n          \
         command: {command}\n          args: {args}\n{mounts}{volumes}",
        claim = args.claim,
        mname = q(&format!("{name}-merge")),
        image = q(image),
        command = flow(&[turret.to_string()]),
        args = flow(&merge_args),
    );
    std::fs::write(k8s_dir.join("campaign.yaml"), campaign)?;
    std::fs::write(k8s_dir.join("merge.yaml"), merge)?;
    let shown = k8s_dir.display();
    println!("sweep submit --k8s: {count} scenarios in {n} shards: {shown}/campaign.yaml and {shown}/merge.yaml");
    println!("  kubectl apply -f {shown}/campaign.yaml");
    println!("  kubectl wait --for=condition=complete --timeout=24h job/{name}");
    println!("  kubectl apply -f {shown}/merge.yaml");
    Ok(())
}

/// Slurm's state of each task of an array job (and of a plain job, under index 0), while it remembers them.
fn job_states(job: &str) -> BTreeMap<u64, (String, String)> {
    let mut states = BTreeMap::new();
    let Ok(text) = slurm("scontrol", &["show", "job", "-o", job]) else { return states };
    for line in text.lines() {
        let field = |k: &str| {
            line.split_whitespace().find_map(|w| w.strip_prefix(k).and_then(|v| v.strip_prefix('='))).unwrap_or("")
        };
        let (state, exit) = (field("JobState").to_string(), field("ExitCode").to_string());
        let tasks = field("ArrayTaskId");
        if tasks.is_empty() {
            states.insert(0, (state.clone(), exit.clone()));
        }
        // Pending tasks are one record: "0-15", "3,5-7%2".
        for part in tasks.split('%').next().unwrap_or("").split(',').filter(|p| !p.is_empty()) {
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            if let (Ok(a), Ok(b)) = (a.parse::<u64>(), b.parse::<u64>()) {
                for i in a..=b.min(a + 1_000_000) {
                    states.insert(i, (state.clone(), exit.clone()));
                }
            }
        }
    }
    states
}

/// Whole rows (newlines) after the header of a sweep.csv; 0 if there is none.
fn rows_written(path: &Path) -> u64 {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(path) else { return 0 };
    let (mut buf, mut lines) = (vec![0u8; 1 << 16], 0u64);
    while let Ok(k) = f.read(&mut buf) {
        if k == 0 {
            break;
        }
        lines += buf[..k].iter().filter(|&&b| b == b'\n').count() as u64;
    }
    lines.saturating_sub(1)
}

fn summary_headline(dir: &Path) -> Option<(String, bool)> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).ok()?).ok()?;
    // One line per law.
    let lines: Vec<&str> = v["headline"].as_array()?.iter().filter_map(|l| l.as_str()).collect();
    Some((lines.join("; "), v["interrupted"].as_bool()?))
}

const FAILED: [&str; 8] =
    ["FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", "BOOT_FAIL", "DEADLINE", "PREEMPTED"];

pub fn status(args: &StatusArgs) -> anyhow::Result<()> {
    let dir = &args.dir;
    let path = dir.join("submission.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| usage(format!("{}: {e} (not a directory `turret sweep submit` wrote)", path.display())))?;
    let sub: Submission = serde_json::from_str(&text).map_err(|e| usage(format!("{}: {e}", path.display())))?;
    let tasks = job_states(&sub.array_job_id);
    let merge_state = job_states(&sub.merge_job_id).remove(&0);
    let mut by: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    let mut written = 0;
    let mut failures = Vec::new();
    for i in 0..sub.shards {
        let shard_dir = dir.join("shards").join(format!("shard-{i}"));
        let expected = shard_ids(sub.count, Some([i, sub.shards])).len() as u64;
        let campaign = output::read_campaign(&shard_dir).ok().flatten();
        // sweep.csv has one row per scenario and law: a scenario is written when all its laws' rows are.
        let n_laws = campaign
            .as_ref()
            .and_then(|c| super::spec::Spec::from_toml_str(&c.sweep).ok())
            .map_or(1, |s| s.campaign.laws.len().max(1)) as u64;
        let lines = rows_written(&shard_dir.join("sweep.csv"));
        let rows = lines / n_laws;
        written += rows;
        let ours = campaign.and_then(|c: CampaignFile| c.shard) == Some([i, sub.shards]);
        let complete = ours && lines == expected * n_laws && summary_headline(&shard_dir).is_some_and(|(_, int)| !int);
        let state = tasks.get(&i);
        let kind = match state.map(|s| s.0.as_str()) {
            _ if complete => "done",
            Some(s) if FAILED.contains(&s) => "failed",
            Some("RUNNING" | "COMPLETING" | "CONFIGURING" | "STAGE_OUT") => "running",
            Some("PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "SUSPENDED" | "RESIZING") => "pending",
            // Finished (or forgotten by Slurm) without a complete shard directory.
            _ => "failed",
        };
        if kind == "failed" {
            let why = state.map_or("not known to Slurm any more".to_string(), |(s, e)| format!("{s}, exit {e}"));
            failures.push(format!(
                "shard {i} ({why}; {rows} of {expected} scenarios; log {}/slurm/shard-{i}.out)",
                dir.display()
            ));
        }
        by.entry(kind).or_default().push(i);
    }
    let n = |k: &str| by.get(k).map_or(0, Vec::len);
    println!(
        "campaign {}: {} scenarios in {} shards (array job {}, merge job {})",
        dir.display(),
        sub.count,
        sub.shards,
        sub.array_job_id,
        sub.merge_job_id
    );
    println!(
        "  shards: {} done, {} running, {} pending, {} failed; {written} of {} scenarios written",
        n("done"),
        n("running"),
        n("pending"),
        n("failed"),
        sub.count
    );
    for f in &failures {
        println!("  failed: {f}");
    }
    let merged = dir.join("merged");
    let merge_failed = match (summary_headline(&merged), &merge_state) {
        (Some((h, false)), _) => {
            println!("  merge: done, {}: {h}", merged.display());
            false
        }
        (_, Some((s, e))) if FAILED.contains(&s.as_str()) => {
            println!("  merge: {s} (exit {e}; log {}/slurm/merge.out)", dir.display());
            true
        }
        (_, Some((s, _))) if s != "COMPLETED" => {
            println!("  merge: {} (job {})", s.to_lowercase(), sub.merge_job_id);
            false
        }
        _ => {
            println!(
                "  merge: failed or lost (no {}/summary.json; log {}/slurm/merge.out)",
                merged.display(),
                dir.display()
            );
            true
        }
    };
    if !failures.is_empty() || merge_failed {
        bail!("{} shard(s) failed{}", failures.len(), if merge_failed { ", the merge did not finish" } else { "" });
    }
    Ok(())
}
