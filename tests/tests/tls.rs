//! TLS between coordinator and workers, and between a client and the coordinator, with a
//! test CA made on the fly (rcgen): the job succeeds with the CA, fails without it.

use std::path::Path;

use grasp_tests::{WorkerProcess, example_part, grasp, reproducible_result, stderr};

/// A CA and a server certificate for `localhost` / `127.0.0.1`, as PEM files in `dir`:
/// `(ca, cert, key)`.
fn make_certificates(dir: &Path) -> (String, String, String) {
    let ca_key = rcgen::KeyPair::generate().expect("key");
    let mut ca_params = rcgen::CertificateParams::new(Vec::<String>::new()).expect("params");
    ca_params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "grasp test CA");
    let ca = ca_params.self_signed(&ca_key).expect("CA");
    let issuer = rcgen::Issuer::from_params(&ca_params, &ca_key);
    let server_key = rcgen::KeyPair::generate().expect("key");
    let server_params =
        rcgen::CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()])
            .expect("params");
    let server = server_params
        .signed_by(&server_key, &issuer)
        .expect("signed");
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write");
        path.to_str().expect("utf-8").to_owned()
    };
    (
        write("ca.pem", ca.pem()),
        write("server.pem", server.pem()),
        write("server.key", server_key.serialize_pem()),
    )
}

#[test]
fn tls_all_the_way() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (ca, cert, key) = make_certificates(dir.path());
    let worker = WorkerProcess::start(&["--threads", "1", "--tls-cert", &cert, "--tls-key", &key]);
    let part = example_part("gusset-plate");
    let part_arg = part.to_str().expect("utf-8");
    let local = dir.path().join("local");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "30",
            "-q",
            "--out",
            local.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    assert!(output.status.success());

    // Straight to the TLS worker, trusting the CA.
    let direct = dir.path().join("direct");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "30",
            "-q",
            "--out",
            direct.to_str().expect("utf-8"),
            "--workers",
            &worker.address,
            "--tls-ca",
            &ca,
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&direct), reproducible_result(&local));

    // Plain text to a TLS worker fails (clearly, without hanging).
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "30",
            "-q",
            "--workers",
            &worker.address,
            "--resolve-timeout",
            "1",
        ],
        dir.path(),
    );
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    assert!(
        stderr(&output).contains("no worker became healthy"),
        "{}",
        stderr(&output)
    );

    // Through a TLS coordinator that talks TLS to the worker.
    let coordinator = WorkerProcess::coordinator(&[
        "--workers",
        &worker.address,
        "--tls-ca",
        &ca,
        "--tls-cert",
        &cert,
        "--tls-key",
        &key,
    ]);
    let port = coordinator.address.rsplit(':').next().expect("port");
    let url = format!("https://localhost:{port}");
    let remote = dir.path().join("remote");
    let output = grasp(
        &[
            "plan",
            part_arg,
            "-n",
            "30",
            "-q",
            "--out",
            remote.to_str().expect("utf-8"),
            "--coordinator",
            &url,
            "--tls-ca",
            &ca,
        ],
        dir.path(),
    );
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(reproducible_result(&remote), reproducible_result(&local));
}
