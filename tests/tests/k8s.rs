//! The Kubernetes manifests in `deploy/k8s/`, checked against the programs they run. No cluster
//! runs here, so the test does what the cluster would: it parses every manifest, resolves each
//! container's environment (ConfigMap keys, the token Secret) and its `$(VAR)` arguments, checks
//! images, ports, probes, services and resources for consistency, and then runs the workloads'
//! exact command lines locally (worker, coordinator, and the one-shot plan Job through them),
//! so a flag or value the binaries do not accept fails here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use grasp_tests::{WorkerProcess, binary, workspace_root};
use serde::Deserialize;
use serde_json::Value;

fn k8s_dir() -> PathBuf {
    workspace_root().join("deploy/k8s")
}

/// Every document of every manifest, by file name.
fn manifests() -> BTreeMap<String, Vec<Value>> {
    let mut all = BTreeMap::new();
    for entry in std::fs::read_dir(k8s_dir()).expect("deploy/k8s exists") {
        let path = entry.expect("directory entry").path();
        if path.extension().is_none_or(|e| e != "yaml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("readable manifest");
        let documents: Vec<Value> = serde_norway::Deserializer::from_str(&text)
            .map(|d| {
                Value::deserialize(d)
                    .unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()))
            })
            .filter(|d| !d.is_null())
            .collect();
        let name = path.file_name().expect("file name").to_string_lossy();
        all.insert(name.into_owned(), documents);
    }
    all
}

fn kind<'a>(all: &'a BTreeMap<String, Vec<Value>>, kind: &str) -> Vec<&'a Value> {
    all.values()
        .flatten()
        .filter(|d| d["kind"] == kind)
        .collect()
}

fn str_of(value: &Value) -> &str {
    value
        .as_str()
        .unwrap_or_else(|| panic!("expected a string, found {value}"))
}

/// The image tag `deploy/build-image.sh` builds by default.
fn built_image_tag() -> String {
    let script = std::fs::read_to_string(workspace_root().join("deploy/build-image.sh"))
        .expect("build-image.sh");
    let line = script
        .lines()
        .find_map(|l| l.strip_prefix("tag=${1:-"))
        .expect("build-image.sh sets tag=${1:-...}");
    line.trim_end_matches('}').to_owned()
}

/// A container's environment as the cluster would give it, with the token Secret's value
/// replaced by `token`.
fn environment(
    container: &Value,
    config: &BTreeMap<String, String>,
    token: &str,
) -> Vec<(String, String)> {
    let mut env = Vec::new();
    for variable in container["env"].as_array().into_iter().flatten() {
        let name = str_of(&variable["name"]).to_owned();
        let from = &variable["valueFrom"];
        let value = if let Some(value) = variable["value"].as_str() {
            value.to_owned()
        } else if from["configMapKeyRef"].is_object() {
            let reference = &from["configMapKeyRef"];
            assert_eq!(reference["name"], "grasp-config", "{name}");
            let key = str_of(&reference["key"]);
            config
                .get(key)
                .unwrap_or_else(|| panic!("{name}: grasp-config has no key {key}"))
                .clone()
        } else if from["secretKeyRef"].is_object() {
            // The README's `kubectl create secret generic grasp-token --from-literal=token=...`.
            assert_eq!(from["secretKeyRef"]["name"], "grasp-token", "{name}");
            assert_eq!(from["secretKeyRef"]["key"], "token", "{name}");
            token.to_owned()
        } else {
            panic!("{name}: no value and no known valueFrom: {variable}");
        };
        env.push((name, value));
    }
    env
}

/// The container's command line with `$(VAR)` expanded from `env`, as the kubelet does.
fn command_line(container: &Value, env: &[(String, String)]) -> Vec<String> {
    let mut line: Vec<String> = container["command"]
        .as_array()
        .expect("every container names its command")
        .iter()
        .map(|v| str_of(v).to_owned())
        .collect();
    for argument in container["args"].as_array().into_iter().flatten() {
        let mut argument = str_of(argument).to_owned();
        while let Some(start) = argument.find("$(") {
            let end = argument[start..].find(')').expect("closed $(") + start;
            let name = &argument[start + 2..end];
            let value = env
                .iter()
                .find(|(n, _)| n == name)
                .unwrap_or_else(|| panic!("argument uses $({name}), which the container lacks"))
                .1
                .clone();
            argument.replace_range(start..=end, &value);
        }
        line.push(argument);
    }
    line
}

/// The value following `flag` on a command line.
fn flag<'a>(line: &'a [String], flag: &str) -> Option<&'a str> {
    line.iter()
        .position(|a| a == flag)
        .and_then(|i| line.get(i + 1))
        .map(String::as_str)
}

fn port_of(address: &str) -> u64 {
    address
        .rsplit(':')
        .next()
        .and_then(|p| p.trim_end_matches('/').parse().ok())
        .unwrap_or_else(|| panic!("no port in {address:?}"))
}

/// Pod templates of the Deployments and Jobs, with their workload names.
fn workloads(all: &BTreeMap<String, Vec<Value>>) -> Vec<(String, &Value)> {
    ["Deployment", "StatefulSet", "Job"]
        .iter()
        .flat_map(|k| kind(all, k))
        .map(|w| {
            (
                str_of(&w["metadata"]["name"]).to_owned(),
                &w["spec"]["template"],
            )
        })
        .collect()
}

#[test]
fn manifests_are_consistent_with_each_other_and_the_image() {
    let all = manifests();
    for (file, documents) in &all {
        for d in documents {
            if d["kind"] == "Kustomization" {
                continue;
            }
            for field in ["apiVersion", "kind"] {
                assert!(d[field].is_string(), "{file}: a document without {field}");
            }
            assert!(
                d["metadata"]["name"].is_string(),
                "{file}: unnamed {}",
                d["kind"]
            );
            if d["kind"] != "Namespace" {
                assert_eq!(
                    d["metadata"]["namespace"], "grasp",
                    "{file}: {}",
                    d["metadata"]
                );
            }
        }
    }
    // kustomization.yaml lists every file that is part of the deployment, and they exist.
    let kustomization = &all["kustomization.yaml"][0];
    let resources: Vec<&str> = kustomization["resources"]
        .as_array()
        .expect("resources")
        .iter()
        .map(str_of)
        .collect();
    for resource in &resources {
        assert!(
            k8s_dir().join(resource).exists(),
            "kustomization lists missing {resource}"
        );
    }
    for file in all.keys() {
        if file != "kustomization.yaml" && file != "plan-job.yaml" {
            assert!(
                resources.contains(&file.as_str()),
                "{file} not in kustomization.yaml"
            );
        }
    }

    let image = built_image_tag();
    let services = kind(&all, "Service");
    for (name, template) in workloads(&all) {
        let spec = &template["spec"];
        assert_eq!(spec["securityContext"]["runAsNonRoot"], true, "{name}");
        // The image's own user (deploy/build-image.sh: USER 10001:10001).
        assert_eq!(spec["securityContext"]["runAsUser"], 10001, "{name}");
        let labels = &template["metadata"]["labels"];
        for container in spec["containers"].as_array().expect("containers") {
            assert_eq!(str_of(&container["image"]), image, "{name}");
            for limit in ["requests", "limits"] {
                for resource in ["cpu", "memory"] {
                    assert!(
                        container["resources"][limit][resource].is_string(),
                        "{name}: no {limit}.{resource}"
                    );
                }
            }
            // The scrape annotations of a server name the port the container serves its
            // metrics on, and its arguments listen there.
            let scraped = &template["metadata"]["annotations"]["prometheus.io/port"];
            let serves = container["ports"].as_array().is_some_and(|p| !p.is_empty());
            assert_eq!(
                scraped.is_string(),
                serves,
                "{name}: scraped if and only if a server"
            );
            if serves {
                let metrics = container["ports"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .find(|p| p["name"] == "metrics")
                    .unwrap_or_else(|| panic!("{name}: no metrics port"));
                assert_eq!(
                    scraped.as_str(),
                    Some(metrics["containerPort"].to_string().as_str()),
                    "{name}"
                );
                let args: Vec<&str> = container["args"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .map(str_of)
                    .collect();
                let listen = args
                    .windows(2)
                    .find(|w| w[0] == "--metrics-listen")
                    .map(|w| w[1])
                    .unwrap_or_else(|| panic!("{name}: no --metrics-listen"));
                assert!(
                    listen.ends_with(&format!(":{}", metrics["containerPort"])),
                    "{name}: {listen}"
                );
            }
            let program = str_of(&container["command"][0]);
            assert!(
                ["/usr/local/bin/grasp", "/usr/local/bin/grasp-worker"].contains(&program),
                "{name}: {program} is not in the image"
            );
            for (port, probe) in container["ports"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|p| p["name"] == "grpc")
                .flat_map(|p| ["readinessProbe", "livenessProbe"].map(|probe| (p, probe)))
            {
                // Servers are probed through gRPC health on the port they listen on.
                assert_eq!(
                    container[probe]["grpc"]["port"], port["containerPort"],
                    "{name}"
                );
            }
        }
        // A service selecting these pods must target a port they expose.
        for service in services.iter().filter(|s| {
            s["spec"]["selector"]
                .as_object()
                .expect("selector")
                .iter()
                .all(|(k, v)| &labels[k] == v)
        }) {
            for port in service["spec"]["ports"].as_array().expect("ports") {
                let target = &port["targetPort"];
                let exposed = spec["containers"]
                    .as_array()
                    .expect("containers")
                    .iter()
                    .flat_map(|c| c["ports"].as_array().cloned().unwrap_or_default())
                    .any(|p| &p["name"] == target || &p["containerPort"] == target);
                assert!(
                    exposed,
                    "{}: targetPort {target} not exposed by {name}",
                    service["metadata"]["name"]
                );
            }
        }
    }
    // Every service selects some workload.
    for service in &services {
        let selector = service["spec"]["selector"].as_object().expect("selector");
        assert!(
            workloads(&all).iter().any(|(_, t)| selector
                .iter()
                .all(|(k, v)| &t["metadata"]["labels"][k] == v)),
            "{} selects nothing",
            service["metadata"]["name"]
        );
    }
    let worker_service = services
        .iter()
        .find(|s| s["metadata"]["name"] == "grasp-worker")
        .expect("a grasp-worker service");
    assert_eq!(
        worker_service["spec"]["clusterIP"], "None",
        "discovery needs a headless service"
    );
}

/// The ConfigMap's data.
fn config_data(all: &BTreeMap<String, Vec<Value>>) -> BTreeMap<String, String> {
    let maps = kind(all, "ConfigMap");
    assert_eq!(maps.len(), 1, "one ConfigMap");
    maps[0]["data"]
        .as_object()
        .expect("data")
        .iter()
        .map(|(k, v)| (k.clone(), str_of(v).to_owned()))
        .collect()
}

/// One workload's container as the cluster would run it.
struct Workload {
    env: Vec<(String, String)>,
    /// The command line with `$(VAR)` expanded.
    line: Vec<String>,
    /// The arguments as written.
    raw_args: Vec<String>,
}

/// The one container of the named workload.
fn workload(
    all: &BTreeMap<String, Vec<Value>>,
    name: &str,
    config: &BTreeMap<String, String>,
    token: &str,
) -> Workload {
    let (_, template) = workloads(all)
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no workload {name}"));
    let containers = template["spec"]["containers"]
        .as_array()
        .expect("containers");
    assert_eq!(containers.len(), 1, "{name}: one container");
    let env = environment(&containers[0], config, token);
    let line = command_line(&containers[0], &env);
    let raw_args = containers[0]["args"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|a| str_of(a).to_owned())
        .collect();
    Workload {
        env,
        line,
        raw_args,
    }
}

/// Replace the value after `flag`.
fn set_flag(line: &mut [String], flag: &str, value: &str) {
    let i = line
        .iter()
        .position(|a| a == flag)
        .unwrap_or_else(|| panic!("{flag} missing from {line:?}"));
    line[i + 1] = value.to_owned();
}

/// Run a server's manifest command line here (the image's paths mapped to this build), with
/// its environment, on a free loopback port.
fn start(line: &[String], env: &[(String, String)], store_dir: &Path) -> WorkerProcess {
    let program = Path::new(&line[0])
        .file_name()
        .expect("program name")
        .to_string_lossy();
    let mut arguments: Vec<String> = line[1..].to_vec();
    set_flag(&mut arguments, "--listen", "127.0.0.1:0");
    // The claim's mount point in the pod is a folder of the test's here.
    if let Some(store) = flag(&arguments, "--store") {
        let name = Path::new(store).file_name().expect("a store file name");
        let here = store_dir.join(name).to_string_lossy().into_owned();
        set_flag(&mut arguments, "--store", &here);
    }
    let arguments: Vec<&str> = arguments.iter().map(String::as_str).collect();
    WorkerProcess::spawn_with_env(&program, &arguments, env)
}

#[test]
fn the_manifests_command_lines_run_as_the_programs_accept_them() {
    let all = manifests();
    let mut config = config_data(&all);
    let token = "k8s-test-token";
    let worker = workload(&all, "grasp-worker", &config, token);
    let coordinator = workload(&all, "grasp-coordinator", &config, token);
    let job = workload(&all, "grasp-plan", &config, token);

    // Ports: what the servers listen on is what the pods expose and the services target.
    let worker_port = port_of(flag(&worker.line, "--listen").expect("worker --listen"));
    let coordinator_port =
        port_of(flag(&coordinator.line, "--listen").expect("coordinator --listen"));
    let exposed = |name: &str| -> u64 {
        let (_, template) = workloads(&all)
            .into_iter()
            .find(|(n, _)| n == name)
            .expect("workload");
        template["spec"]["containers"][0]["ports"][0]["containerPort"]
            .as_u64()
            .expect("containerPort")
    };
    assert_eq!(exposed("grasp-worker"), worker_port);
    assert_eq!(exposed("grasp-coordinator"), coordinator_port);
    // The coordinator's job store lies on a PersistentVolumeClaim of its StatefulSet.
    let store = flag(&coordinator.line, "--store").expect("the coordinator keeps a store");
    let set = kind(&all, "StatefulSet")
        .into_iter()
        .find(|s| s["metadata"]["name"] == "grasp-coordinator")
        .expect("the coordinator is a StatefulSet");
    assert_eq!(set["spec"]["replicas"], 1, "one coordinator per store");
    let claims: Vec<&str> = set["spec"]["volumeClaimTemplates"]
        .as_array()
        .expect("volumeClaimTemplates")
        .iter()
        .map(|c| str_of(&c["metadata"]["name"]))
        .collect();
    let mounts = set["spec"]["template"]["spec"]["containers"][0]["volumeMounts"]
        .as_array()
        .expect("volumeMounts");
    assert!(
        mounts.iter().any(|m| claims.contains(&str_of(&m["name"]))
            && Path::new(store).starts_with(str_of(&m["mountPath"]))),
        "--store {store} is not on a claim: {mounts:?}"
    );
    // The coordinator looks for the workers under the headless service's cluster name, and
    // the Job finds the coordinator under its service's.
    let dns = flag(&coordinator.line, "--workers-dns").expect("--workers-dns");
    assert_eq!(
        dns,
        format!("grasp-worker.grasp.svc.cluster.local:{worker_port}")
    );
    let url = flag(&job.line, "--coordinator").expect("--coordinator");
    assert_eq!(
        url,
        format!("http://grasp-coordinator.grasp.svc.cluster.local:{coordinator_port}")
    );
    let service_port = |name: &str| -> u64 {
        kind(&all, "Service")
            .into_iter()
            .find(|s| s["metadata"]["name"] == name)
            .and_then(|s| s["spec"]["ports"][0]["port"].as_u64())
            .unwrap_or_else(|| panic!("service {name}"))
    };
    assert_eq!(service_port("grasp-worker"), worker_port);
    assert_eq!(service_port("grasp-coordinator"), coordinator_port);
    // Every variable a container gets is passed on as an argument, or read by the program
    // itself, as its --help says.
    for (name, w, help_args) in [
        ("grasp-worker", &worker, vec!["--help"]),
        (
            "grasp-coordinator",
            &coordinator,
            vec!["coordinator", "--help"],
        ),
        ("grasp-plan", &job, vec!["plan", "--help"]),
    ] {
        let program = Path::new(&w.line[0])
            .file_name()
            .expect("program")
            .to_string_lossy()
            .into_owned();
        let help = std::process::Command::new(binary(&program))
            .args(&help_args)
            .output()
            .expect("--help runs");
        let help = String::from_utf8_lossy(&help.stdout);
        for (variable, _) in &w.env {
            let passed_on = w
                .raw_args
                .iter()
                .any(|a| a.contains(&format!("$({variable})")));
            assert!(
                passed_on || help.contains(variable.as_str()),
                "{name}: {program} neither reads {variable} nor gets it as an argument"
            );
        }
    }

    // Now run them: the worker as the manifest says, the coordinator pointed at it (the only
    // value changed: the cluster's DNS name becomes this worker's loopback address), and the
    // plan Job through the coordinator.
    let stores = tempfile::tempdir().expect("tempdir");
    let worker = start(&worker.line, &worker.env, stores.path());
    let local_port = port_of(&worker.address);
    config.insert(
        "GRASP_WORKERS_DNS".to_owned(),
        format!("localhost:{local_port}"),
    );
    let local = workload(&all, "grasp-coordinator", &config, token);
    let coordinator = start(&local.line, &local.env, stores.path());
    for server in [&worker, &coordinator] {
        let health = grasp_tests::grasp(&["health", &server.address], &workspace_root());
        assert!(health.status.success(), "{}", grasp_tests::stderr(&health));
    }

    let Workload {
        env: job_env,
        line: mut job_line,
        ..
    } = job;
    let results = tempfile::tempdir().expect("tempdir");
    set_flag(
        &mut job_line,
        "--coordinator",
        &format!("http://{}", coordinator.address),
    );
    set_flag(
        &mut job_line,
        "--out",
        &results.path().join("l-bracket").to_string_lossy(),
    );
    // The image holds the examples at /work/examples; here they are in the workspace.
    for argument in job_line.iter_mut() {
        if let Some(rest) = argument.strip_prefix("/work/") {
            *argument = workspace_root().join(rest).to_string_lossy().into_owned();
        }
    }
    let output = std::process::Command::new(binary("grasp"))
        .args(&job_line[1..])
        .envs(job_env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .output()
        .expect("grasp runs");
    assert!(output.status.success(), "{}", grasp_tests::stderr(&output));
    assert!(results.path().join("l-bracket/result.json").exists());
    // And the token is really required: without it the coordinator refuses the job.
    let refused = std::process::Command::new(binary("grasp"))
        .args(&job_line[1..])
        .env_remove("GRASP_TOKEN")
        .output()
        .expect("grasp runs");
    assert!(
        !refused.status.success(),
        "a job without the token was accepted"
    );
}
