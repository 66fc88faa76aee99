//! Hostile and careless input to every command of the `dart` binary (issue 14, part
//! 1): each case gets a clear error naming the flag or file, or its defined behaviour;
//! never a signal, a hang, unbounded memory or "ok" for nonsense. Every child runs
//! under a 4 GiB address-space limit and a timeout ([`common::dart_bounded`]), so that
//! a regression fails the test instead of taking the machine down.

mod common;
use common::{HOSTILE_MEM, dart_bounded, mkfifo, write_pgm};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    common::tmp("hostile", name)
}

/// `dart ARGS` bounded in memory and to 30 s.
fn dart(args: &[&str]) -> (i32, String, String) {
    dart_bounded(args, HOSTILE_MEM, 30)
}

/// Asserts exit status 2 (usage or input error) and that stderr has `says`.
#[track_caller]
fn refused(args: &[&str], says: &str) {
    let (code, out, err) = dart(args);
    assert_eq!(code, 2, "{args:?}: {out}{err}");
    assert!(err.contains(says), "{args:?}: `{says}` not in {err}");
    assert!(
        err.starts_with("error: ") || err.contains(": error: "),
        "{err}"
    );
}

fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn detect_checks_images_and_settings_before_the_c_library() {
    // the AprilTag library segfaults on fewer than 3 rows and on decimate 1e308 (its
    // integer conversion), aborts on 32768 px and more (an assertion)
    let (tiny, small, wide, ok) = (
        tmp("1x1.pgm"),
        tmp("2x2.pgm"),
        tmp("wide.pgm"),
        tmp("ok.pgm"),
    );
    write_pgm(&tiny, 1, 1, 128);
    write_pgm(&small, 2, 2, 128);
    write_pgm(&wide, 40000, 2, 128);
    write_pgm(&ok, 100, 100, 128);
    refused(
        &["detect", s(&tiny)],
        "1x1.pgm: image of 1x1 px: the AprilTag detector needs at least 8x8 px",
    );
    refused(&["detect", s(&small)], "image of 2x2 px");
    refused(
        &["detect", s(&wide)],
        "image of 40000x2 px: the detector takes at most 32767 px per side",
    );
    refused(
        &["detect", "--backend", "opencv", s(&wide)],
        "at most 32767 px per side",
    );
    for d in ["1e308", "0", "NaN", "2.5", "17"] {
        refused(
            &["detect", "--decimate", d, s(&ok)],
            "must be 1, 1.5 or a whole number from 2 to 16",
        );
    }
    refused(
        &["detect", "--decimate", "16", s(&ok)],
        "image of 100x100 px is 7x7 px after decimate 16",
    );
    // what the library takes runs: a flat image has no tags
    for d in ["1", "1.5", "2"] {
        let (code, out, err) = dart(&["detect", "--decimate", d, s(&ok)]);
        assert_eq!(code, 0, "{d}: {err}");
        assert!(out.contains("ok.pgm: 0 tags"), "{out}");
    }
    // not images
    refused(&["detect", "/dev/zero"], "/dev/zero: not a regular file");
    refused(&["detect", "/"], "/: not a regular file");
    let empty = tmp("empty.png");
    std::fs::write(&empty, b"").unwrap();
    refused(&["detect", s(&empty)], "empty.png: cannot read the image");
    // a header claiming 40000x40000 px: OpenCV's size assertion, now naming the file
    let bomb = tmp("bomb.pgm");
    let mut b = b"P5\n40000 40000\n255\n".to_vec();
    b.extend([0u8; 100]);
    std::fs::write(&bomb, b).unwrap();
    refused(
        &["detect", s(&bomb)],
        "bomb.pgm: cannot read the image: more than 2^30 pixels, the most OpenCV reads",
    );
}

#[test]
fn calibrate_bounds_the_board_and_the_images() {
    // 99999x99999 inner corners made OpenCV allocate 240 GB
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/vision/tests/data/chessboard");
    let out = tmp("cam.ron");
    let o = s(&out);
    for b in ["99999x99999", "101x6", "2x6", "0x0", "9x", "ax6", "1e3x6"] {
        let a = [
            "calibrate",
            "--images",
            dir,
            "--board",
            b,
            "--square",
            "0.025",
            "--out",
            o,
        ];
        refused(&a, &format!("--board {b}: "));
    }
    for q in ["NaN", "inf", "0", "1e308"] {
        let a = [
            "calibrate",
            "--images",
            dir,
            "--board",
            "9x6",
            "--square",
            q,
            "--out",
            o,
        ];
        refused(&a, "--square");
    }
    // an empty directory, a file where a directory is expected
    let empty = tmp("no-images");
    std::fs::create_dir_all(&empty).unwrap();
    refused(
        &[
            "calibrate",
            "--images",
            s(&empty),
            "--board",
            "9x6",
            "--square",
            "0.02",
        ],
        "no image files",
    );
    refused(
        &[
            "calibrate",
            "--images",
            "/dev/null",
            "--board",
            "9x6",
            "--square",
            "0.02",
        ],
        "/dev/null: Not a directory",
    );
    assert!(!out.exists(), "nothing written on errors");
}

#[test]
fn camera_files_are_validated() {
    let photo = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/vision/tests/data/aruco/singlemarkersoriginal.jpg"
    );
    let cam = |name: &str, text: &str| {
        let p = tmp(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    // width 4294967295 made vision-fit panic (capacity overflow)
    let huge = cam(
        "huge.ron",
        "(u0: 330.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.0, width: 4294967295, height: 660)",
    );
    refused(
        &["vision-fit", "--frames", "10", "--camera", s(&huge)],
        "an image of 4294967295x660 px: at most 32767 px per side",
    );
    // a focal length of 1e300 px dropped every pose without a word
    let absurd = cam(
        "absurd.ron",
        "(u0: 320.0, v0: 240.0, rho_x: 1e300, rho_y: 1e300, k_ud: 0.0, width: 640, height: 480)",
    );
    refused(
        &["detect", "--camera", s(&absurd), photo],
        "rho_x 1e300 px gives a horizontal field of view of 0.000 degrees",
    );
    // a camera of another size than the image gave poses
    let small = cam(
        "small.ron",
        "(u0: 5.0, v0: 5.0, rho_x: 50.0, rho_y: 50.0, k_ud: 0.0, width: 10, height: 10)",
    );
    refused(
        &[
            "detect",
            "--backend",
            "opencv",
            "--dict",
            "aruco_6x6_250",
            "--camera",
            s(&small),
            photo,
        ],
        "the image is 640x480 px, the camera file describes a 10x10 px camera",
    );
    // a 640x480 camera file fits and gives the poses of the 6 markers
    let fits = cam(
        "fits.ron",
        "(u0: 320.0, v0: 240.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.0, width: 640, height: 480)",
    );
    let (code, out, err) = dart(&[
        "detect",
        "--backend",
        "opencv",
        "--dict",
        "aruco_6x6_250",
        "--camera",
        s(&fits),
        photo,
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.matches("p_marker_cam").count(), 6, "{out}");
    refused(
        &[
            "vision-fit",
            "--frames",
            "10",
            "--camera",
            s(&fits),
            "--tag-size",
            "1e308",
        ],
        "--tag-size 1e308: must be a size in metres",
    );
}

#[test]
fn endless_and_oversized_files_end_at_their_limits() {
    // each grew to 8-10 GB before; the limits are in the errors
    refused(
        &["replay", "/dev/zero"],
        "/dev/zero: larger than 1 GiB, the most a log may have",
    );
    refused(
        &[
            "block",
            "madgwick",
            "--input",
            "/dev/zero",
            "--output",
            s(&tmp("o.csv")),
        ],
        "/dev/zero:1: a line longer than 1 MiB, the most a CSV line may have",
    );
    let photo = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/vision/tests/data/aruco/singlemarkersoriginal.jpg"
    );
    refused(
        &["detect", "--camera", "/dev/zero", photo],
        "--camera /dev/zero: larger than 65536 bytes, the most a camera file may have",
    );
    refused(
        &["vision-fit", "--camera", "/dev/zero"],
        "larger than 65536 bytes, the most a camera file may have",
    );
    // an include of /dev/zero
    let g = tmp("includes-zero.ron");
    std::fs::write(&g, "(include: [\"/dev/zero\"])\n").unwrap();
    let (code, out, _) = dart(&["graph", "check", s(&g)]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("larger than 1 MiB, the most a graph file may have"),
        "{out}"
    );
    // a sparse 2 GiB file (no disk used): refused by its size, before any read
    let big = tmp("big.mcap");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    refused(
        &["replay", s(&big)],
        "big.mcap: larger than 1 GiB, the most a log may have",
    );
    std::fs::remove_file(&big).unwrap();
    // a log whose chunk declares 5 GiB of messages (a compressed bomb)
    let bomb = tmp("bomb.mcap");
    let mut f = b"\x89MCAP0\r\n".to_vec();
    f.push(0x06);
    f.extend(34u64.to_le_bytes());
    f.extend([0u8; 16]);
    f.extend((5u64 << 30).to_le_bytes());
    f.extend([0u8; 10]);
    f.extend(b"\x89MCAP0\r\n");
    std::fs::write(&bomb, f).unwrap();
    refused(
        &["replay", s(&bomb)],
        "its chunks hold 5120 MiB of messages, more than the 2048 MiB",
    );
}

#[test]
fn fifos_directories_and_missing_paths_are_errors() {
    let fifo = tmp("fifo");
    mkfifo(&fifo);
    let f = s(&fifo).to_string();
    let photo = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/vision/tests/data/aruco/singlemarkersoriginal.jpg"
    );
    let out_csv = s(&tmp("out.csv")).to_string();
    // inputs: a FIFO nobody writes to blocked `open` forever; now a bounded wait of 5 s
    // (run in parallel: one wait for all)
    let waits: Vec<Vec<String>> = vec![
        vec!["run".into(), f.clone(), "--lockstep".into()],
        vec!["replay".into(), f.clone()],
        vec!["graph".into(), "check".into(), f.clone()],
        vec![
            "block".into(),
            "madgwick".into(),
            "--input".into(),
            f.clone(),
            "--output".into(),
            out_csv.clone(),
        ],
        vec!["detect".into(), "--camera".into(), f.clone(), photo.into()],
    ];
    let handles: Vec<_> = waits
        .into_iter()
        .map(|a| {
            std::thread::spawn(move || {
                let args: Vec<&str> = a.iter().map(String::as_str).collect();
                (a.clone(), dart(&args))
            })
        })
        .collect();
    for h in handles {
        let (a, (code, out, err)) = h.join().unwrap();
        let expect = if a[0] == "graph" { 1 } else { 2 };
        assert_eq!(code, expect, "{a:?}: {out}{err}");
        assert!(
            format!("{out}{err}").contains("a FIFO that nobody wrote to within 5 s"),
            "{a:?}: {out}{err}"
        );
    }
    // outputs: a FIFO nobody reads, or a log/video (which seek) into a FIFO
    let ok_csv = tmp("ok.csv");
    std::fs::write(
        &ok_csv,
        "imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n0,0,0,0,0,-9.8\n",
    )
    .unwrap();
    refused(
        &["block", "madgwick", "--input", s(&ok_csv), "--output", &f],
        "a FIFO that nobody reads",
    );
    refused(
        &[
            "run",
            "example_hover",
            "--lockstep",
            "--duration",
            "1",
            "--record",
            &f,
        ],
        "a FIFO or socket",
    );
    refused(&["detect", &f], "not a regular file");
    // a FIFO with a writer is read like a file
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            use std::os::unix::fs::OpenOptionsExt;
            // open without blocking once the reader is there (ENXIO before), so that a
            // failing reader cannot hang the test
            for _ in 0..1000 {
                let w = std::fs::OpenOptions::new()
                    .write(true)
                    .custom_flags(libc::O_NONBLOCK)
                    .open(&fifo);
                if let Ok(mut w) = w {
                    let text = "imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n0,0,0,0,0,-9.8\n0,0,0,0,0,-9.8\n";
                    std::io::Write::write_all(&mut w, text.as_bytes()).unwrap();
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            panic!("no reader opened the FIFO within 10 s");
        })
    };
    let (code, _, err) = dart(&["block", "madgwick", "--input", &f, "--output", &out_csv]);
    writer.join().unwrap();
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read_to_string(&out_csv).unwrap().lines().count(),
        3
    );
    // directories
    refused(
        &["run", "/", "--lockstep"],
        "cannot read `/`: is a directory",
    );
    refused(&["replay", "/"], "/: is a directory");
    refused(
        &["block", "madgwick", "--input", "/", "--output", &out_csv],
        "--input /: is a directory",
    );
    refused(
        &["block", "madgwick", "--input", s(&ok_csv), "--output", "/"],
        "--output /: is a directory",
    );
    refused(
        &["run", "example_hover", "--lockstep", "--record", "/"],
        "--record /: is a directory",
    );
    // missing
    refused(
        &["replay", "/nonexistent/a.mcap"],
        "/nonexistent/a.mcap: No such file",
    );
    refused(
        &["run", "/nonexistent/g.ron"],
        "cannot read `/nonexistent/g.ron`",
    );
    // the input file as output would be emptied before it is read
    refused(
        &[
            "block",
            "madgwick",
            "--input",
            s(&ok_csv),
            "--output",
            s(&ok_csv),
        ],
        "is the input file",
    );
}

#[test]
fn unwritable_outputs_fail_before_the_run() {
    // each is refused in milliseconds, not after a flight
    refused(&["sim", "--report", "/proc/x"], "--report /proc/x: ");
    refused(
        &["sim", "--record", "/proc/x/y.mcap"],
        "--record /proc/x/y.mcap",
    );
    refused(
        &[
            "run",
            "example_hover",
            "--lockstep",
            "--record",
            "/proc/x.mcap",
        ],
        "--record /proc/x.mcap",
    );
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/vision/tests/data/chessboard");
    refused(
        &[
            "calibrate",
            "--images",
            dir,
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            "/proc/x/cam.ron",
        ],
        "--out /proc/x/cam.ron: no such directory",
    );
    refused(
        &[
            "calibrate",
            "--images",
            dir,
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--out",
            "/",
        ],
        "--out /: is a directory",
    );
    // --wires without --record is a usage error, not ignored
    let (code, _, err) = dart(&[
        "run",
        "example_hover",
        "--lockstep",
        "--wires",
        "target.setpoint",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--record"), "{err}");
}

/// Every numeric flag with NaN, infinities, negative, zero and 1e308 (where those
/// are nonsense): exit 2 with a message naming the flag (clap's for a negative
/// number, which it reads as an unknown option).
#[test]
fn absurd_numbers_are_refused_by_every_numeric_flag() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/vision/tests/data/chessboard");
    let img = tmp("flat.pgm");
    write_pgm(&img, 64, 64, 100);
    let csv = tmp("imu.csv");
    std::fs::write(
        &csv,
        "imu.gyro.x,imu.gyro.y,imu.gyro.z,imu.accel.x,imu.accel.y,imu.accel.z\n0,0,0,0,0,-9.8\n",
    )
    .unwrap();
    let out = tmp("o.csv");
    // (a negative number is read by clap as an unknown option: one case of it below)
    let all = ["NaN", "inf", "0", "1e308"];
    let no_zero = ["NaN", "inf", "1e308"];
    let cases: Vec<(Vec<&str>, &str, &[&str])> = vec![
        (
            vec!["run", "example_hover", "--lockstep"],
            "--duration",
            &all,
        ),
        (vec!["sim"], "--duration", &all),
        (vec!["sim"], "--speed", &all),
        (vec!["sim"], "--settle", &no_zero),
        (vec!["graph", "check", "example_hover"], "--calibrate", &all),
        (vec!["graph", "check", "example_hover"], "--margin", &all),
        (vec!["detect", s(&img)], "--tag-size", &all),
        (vec!["detect", s(&img)], "--decimate", &all),
        (vec!["detect", s(&img)], "--sigma", &no_zero),
        (
            vec!["calibrate", "--images", dir, "--board", "9x6"],
            "--square",
            &all,
        ),
        (vec!["vision-fit", "--frames", "10"], "--tag-size", &all),
        (vec!["vision-fit", "--frames", "10"], "--noise", &no_zero),
        (vec!["vision-fit"], "--frames", &["0", "-1", "1e308", "NaN"]),
        (vec!["sim"], "--speed", &["-1"]),
        (
            vec!["block", "madgwick", "--input", s(&csv), "--output", s(&out)],
            "--rate",
            &["0", "4294967295", "NaN"],
        ),
    ];
    let mut n = 0;
    for (pre, flag, values) in &cases {
        for v in *values {
            let mut a = pre.clone();
            a.extend([*flag, v]);
            let (code, o, err) = dart(&a);
            assert_eq!(code, 2, "{a:?}: {o}{err}");
            if !v.starts_with('-') {
                assert!(err.contains(flag), "{a:?}: {err}");
            }
            n += 1;
        }
    }
    assert!(n > 50, "{n} cases");
    for d in ["0 1", "NaN 1", "1 inf", "2 1", "1 1e308"] {
        let mut a = vec!["vision-fit", "--frames", "10", "--distance"];
        a.extend(d.split(' '));
        refused(&a, "--distance MIN MAX");
    }
    // huge parameter values: refused with the parameter named, in bounded memory
    refused(
        &[
            "run",
            "example_hover",
            "--lockstep",
            "--param",
            "target.p_fixed=(1e308, 0.0, 0.0)",
        ],
        "parameter `p_fixed`",
    );
    let long = format!("target.p_fixed=({})", "1.0, ".repeat(20_000));
    refused(
        &["run", "example_hover", "--lockstep", "--param", &long],
        "parameter `p_fixed`",
    );
    refused(
        &[
            "block",
            "madgwick",
            "--param",
            "beta=NaN",
            "--input",
            s(&csv),
            "--output",
            s(&out),
        ],
        "--param: parameter `beta`",
    );
}

#[test]
fn durations_past_the_longest_logical_time_are_refused_in_every_executor() {
    // `--duration 1e19` hung (ticks overflow); lockstep and sim are in tests/cli.rs
    for args in [
        &["run", "example_hover", "--duration", "1e19"][..],
        &["sim", "--realtime", "--duration", "1e19"],
        &["sim", "--vision", "rendered", "--duration", "1e19"],
    ] {
        refused(
            args,
            "--duration: 1e19 s is longer than the longest logical time",
        );
    }
}

/// A graph file that includes a built-in graph and overrides one block's parameters.
fn graph_with(name: &str, base: &str, block: &str, params: &str) -> PathBuf {
    let p = tmp(name);
    std::fs::write(
        &p,
        format!("(\n    include: [\"{base}\"],\n    blocks: {{\n        \"{block}\": (params: ({params})),\n    }},\n)\n"),
    )
    .unwrap();
    p
}

#[test]
fn graph_check_rejects_what_run_rejects() {
    // parameter checks done when a block is built (camera models, tag sizes, gate
    // positions, detector settings) run in `graph check` too, naming the parameter
    let cases = [
        (
            graph_with(
                "cam.ron",
                "dart2_gates_rendered.ron",
                "detector",
                "camera: (u0: 330.0, v0: 330.0, rho_x: 1e300, rho_y: 500.0, k_ud: 0.1, width: 660, height: 660)",
            ),
            "parameter `camera`: rho_x 1e300 px gives a horizontal field of view",
        ),
        (
            graph_with(
                "sizes.ron",
                "dart2_gates_rendered.ron",
                "detector",
                "tag_sizes: [(1, -0.2)]",
            ),
            "parameter `tag_sizes`: sizes must be positive",
        ),
        (
            graph_with(
                "decimate.ron",
                "dart2_gates_rendered.ron",
                "detector",
                "decimate: 2.5",
            ),
            "parameter `decimate`: 2.5: must be 1, 1.5 or a whole number from 2 to 16",
        ),
        (
            graph_with(
                "gate.ron",
                "dart2_gates.ron",
                "camera",
                "world: (gates: [(id: 0, p_fixed: (NaN, 1.0, -5.0), psi: 0.0, tag_offset: (0.0, 0.5, 0.0))])",
            ),
            "parameter `world`: gate 0: non-finite pose",
        ),
        (
            graph_with(
                "render.ron",
                "dart2_gates_rendered.ron",
                "render",
                "camera: (u0: 900.0, v0: 330.0, rho_x: 500.0, rho_y: 500.0, k_ud: 0.1, width: 660, height: 660)",
            ),
            "parameter `camera`: u0 900.0 px: the principal point lies outside the 660x660 px image",
        ),
    ];
    for (file, says) in &cases {
        let (code, out, _) = dart(&["graph", "check", s(file)]);
        assert_eq!(code, 1, "{}: {out}", file.display());
        assert!(
            out.contains(says),
            "check {}: `{says}` not in {out}",
            file.display()
        );
        assert!(out.contains(&format!("{}:", file.display())), "{out}");
        let (code, _, err) = dart(&["run", s(file), "--lockstep", "--duration", "0.1"]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(says), "run {}: {err}", file.display());
    }
    // and what checks, runs
    let fine = graph_with(
        "fine.ron",
        "dart2_gates_rendered.ron",
        "detector",
        "decimate: 1.5",
    );
    let (code, out, _) = dart(&["graph", "check", s(&fine)]);
    assert_eq!(code, 0, "{out}");
    let (code, _, err) = dart(&["run", s(&fine), "--lockstep", "--duration", "0.2"]);
    assert_eq!(code, 0, "{err}");
}

/// Drivers given the wrong thing where a device belongs (a directory, a FIFO, a regular
/// file, /dev/null, /dev/zero as a video): `dart run` refuses to start, one error per
/// driver at its graph line saying what the path is, exit 2, at once (no open blocks on
/// a FIFO, no read of /dev/zero); `dart devices` reports each not ok (exit 1);
/// `dart drivers` and `dart devices` refuse bad names and options.
#[test]
fn drivers_refuse_what_is_not_their_device() {
    let fifo = tmp("serial.fifo");
    mkfifo(&fifo);
    let dir = tmp("a_dir");
    std::fs::create_dir_all(&dir).unwrap();
    let file = tmp("plain.txt");
    std::fs::write(&file, "not a tty").unwrap();
    let graph = tmp("wrong_devices.ron");
    std::fs::write(
        &graph,
        format!(
            r#"(
    blocks: {{ "rx": (kind: "link_decode", rate: 200) }},
    drivers: {{
        "null": (kind: "serial_link", params: (path: "/dev/null")),
        "dir": (kind: "serial_link", params: (path: "{dir}")),
        "fifo": (kind: "sbus_uart", params: (path: "{fifo}")),
        "plain": (kind: "serial_link", params: (path: "{file}")),
        "zero": (kind: "camera", params: (source: "file", file: "/dev/zero")),
        "vdir": (kind: "camera", params: (source: "file", file: "{dir}")),
        "bus": (kind: "altimu", params: (bus: "/dev/null")),
        "bus_dir": (kind: "altimu", params: (bus: "{dir}")),
        "mav": (kind: "mavlink_pose", params: (address: "serial:/dev/null:115200")),
    }},
    wires: ["null.rx -> rx.frame"],
)"#,
            dir = s(&dir),
            fifo = s(&fifo),
            file = s(&file)
        ),
    )
    .unwrap();
    let (code, out, err) = dart(&["run", s(&graph), "--duration", "1"]);
    assert_eq!(code, 2, "{out}{err}");
    let line = |driver: &str| {
        err.lines()
            .find(|l| l.contains(&format!("driver `{driver}` (")))
            .unwrap_or_else(|| panic!("no error for `{driver}`: {err}"))
            .to_string()
    };
    for (driver, says) in [
        (
            "null",
            "a character device that is not a terminal, not a serial port",
        ),
        ("dir", "a directory, not a serial port"),
        ("fifo", "a FIFO, not a serial port"),
        ("plain", "a regular file, not a serial port"),
        ("zero", "/dev/zero: a device, not a video file"),
        ("vdir", "a directory, not a video file"),
        ("bus", "a device that is not an I2C bus"),
        ("bus_dir", "not a device, not an I2C bus"),
        ("mav", "a character device that is not a terminal"),
    ] {
        let l = line(driver);
        assert!(l.contains(says), "`{says}` not in {l}");
        assert!(
            l.starts_with(&format!("{}:", s(&graph))),
            "at its line: {l}"
        );
    }
    assert!(!err.contains("panicked"), "{err}");
    let (code, out, _) = dart(&["devices", s(&graph), "--wait", "0.1"]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("9 of 9 devices not ok"), "{out}");

    refused(&["drivers", "serial_lnk"], "did you mean `serial_link`");
    refused(&["drivers", "madgwick"], "`madgwick` is a block kind");
    refused(&["devices", s(&graph), "--wait", "nan"], "--wait");
    refused(&["devices", s(&graph), "--wait", "1e308"], "--wait 1e308");
    refused(&["devices", s(&tmp("no_such.ron"))], "no_such.ron");
}

/// Errors that named the wrong cause: `--report` onto a device said "File exists", a
/// Vec3 of two numbers "Expected opening `[`", a NaN component "outside [a, b]".
#[test]
fn errors_name_the_file_and_the_real_cause() {
    refused(
        &["sim", "--duration", "1", "--report", "/dev/full"],
        "--report /dev/full: is a device, not a directory (--report writes a directory of files)",
    );
    let file = tmp("report-is-a-file");
    std::fs::write(&file, "x").unwrap();
    refused(
        &["sim", "--duration", "1", "--report", s(&file)],
        &format!("--report {}: is a file, not a directory", file.display()),
    );
    // --compare refuses it before flying (it used to fly every variant first)
    let (code, _, err) = dart_bounded(
        &[
            "sim",
            "--compare",
            "dart10_fcf_cf",
            "dart10_fcf_mf",
            "--duration",
            "600",
            "--report",
            "/dev/full",
        ],
        HOSTILE_MEM,
        20,
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--report /dev/full: is a device"), "{err}");

    // a Vec3 takes three numbers: said so at the value's file:line:col
    let two = graph_with(
        "vec3-two.ron",
        "example_hover.ron",
        "target",
        "p_fixed: (1.0, 2.0)",
    );
    let (code, out, _) = dart(&["graph", "check", s(&two)]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains(&format!("{}:4:", two.display()))
            && out.contains(
                "parameter `p_fixed`: a Vec3 takes three numbers, (x, y, z) or [x, y, z]; got 2"
            ),
        "{out}"
    );
    assert!(!out.contains("Expected opening"), "{out}");
    refused(
        &[
            "run",
            "example_hover",
            "--param",
            "target.p_fixed=[1, 2, 3, 4]",
            "--duration",
            "0.1",
        ],
        "a Vec3 takes three numbers, (x, y, z) or [x, y, z]; got 4",
    );
    // NaN is not outside a range: it is not a number
    for v in ["(0.0, NaN, 4.0)", "(inf, 0, 4)"] {
        let (code, _, err) = dart(&[
            "run",
            "example_hover",
            "--lockstep",
            "--duration",
            "0.1",
            "--param",
            &format!("target.p_fixed={v}"),
        ]);
        assert_eq!(code, 2, "{v}: {err}");
        assert!(
            err.contains("parameter `p_fixed`") && err.contains("must be finite"),
            "{v}: {err}"
        );
        assert!(!err.contains("outside"), "{v}: {err}");
    }
    let nan = graph_with("psi-nan.ron", "example_hover.ron", "target", "psi: NaN");
    let (code, out, _) = dart(&["graph", "check", s(&nan)]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("parameter `psi`: value NaN must be finite"),
        "{out}"
    );
}

/// A replay that compares nothing is not "ok": a log of a graph whose every block is a
/// source (fed from the log, never re-executed).
#[test]
fn a_replay_that_compares_nothing_is_not_ok() {
    let log = tmp("all-sources.mcap");
    let (code, _, err) = dart(&[
        "run",
        "example_hover",
        "--lockstep",
        "--duration",
        "0.5",
        "--record",
        s(&log),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = dart(&["replay", s(&log)]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(!out.contains("ok"), "{out}");
    assert!(
        err.contains("nothing to compare") && err.contains("so nothing was checked"),
        "{err}"
    );
    assert!(err.contains(s(&log)), "{err}");
    let _ = std::fs::remove_file(&log);
}

/// The HIL handshake's numbers come from the network: a `Welcome` with a zero scale,
/// step or window (a division by zero, a window loop that never advances) or numbers
/// that overflow, and a `Hello` whose deadlines overflow on the mission's time base,
/// are refused with the reason, not a panic or a hang.
#[test]
fn a_hostile_hil_handshake_is_refused_not_a_crash() {
    use dart::hil::{self, Welcome};
    use dart_framework::exec::Runtime;
    let src = dart::builtin_graphs();
    let reg = dart::registry().unwrap();
    let load = |n: &str| dart_framework::graph::load_runnable(&src, n, &reg, &[]).unwrap();
    let drone = load("dart2_drone.ron");
    let server = Runtime::new(load("hil_dart2.ron"), 1).unwrap();
    let hello = hil::hello(
        &Runtime::new(drone.clone(), 1).unwrap(),
        "dart2_drone",
        1,
        10.0,
    );
    let w = hil::plan(&server, &hello, &[]).unwrap().welcome;
    let g = hil::rebase(drone.clone(), &w).unwrap();
    assert_eq!(g.time.base_hz, w.base_hz);
    let base = drone.time.base_hz;
    let cases = [
        (
            Welcome {
                scale: 0,
                ..w.clone()
            },
            "is not 0 times the drone's",
        ),
        (
            Welcome {
                base_hz: w.base_hz + 1,
                ..w.clone()
            },
            "times the drone's",
        ),
        (
            Welcome {
                scale: u64::MAX / base + 1,
                base_hz: 0,
                ..w.clone()
            },
            "times the drone's",
        ),
        (
            Welcome {
                window: 0,
                ..w.clone()
            },
            "window of 0 ticks",
        ),
        (
            Welcome {
                chunk: 0,
                ..w.clone()
            },
            "within its 0-tick step",
        ),
        (
            Welcome {
                window: w.scale * 3 + 1,
                chunk: u64::MAX,
                scale: 3,
                base_hz: base * 3,
                ..w.clone()
            },
            "not a whole number of drone ticks",
        ),
    ];
    for (bad, says) in &cases {
        let e = hil::rebase(drone.clone(), bad).err().expect("refused");
        assert!(e.contains(says), "{bad:?}: {e}");
    }
    // a huge scale that the time base allows no more: refused by the time base or the
    // deadlines, never an overflow
    let huge = Welcome {
        scale: 1 << 40,
        base_hz: base << 40,
        window: 1 << 40,
        chunk: 1 << 41,
        ..w.clone()
    };
    assert!(hil::rebase(drone.clone(), &huge).is_err());
    // a drone block whose deadline overflows on the mission's time base differs from
    // the mission's block: refused by name
    let mut h = hello.clone();
    let b = h
        .blocks
        .iter_mut()
        .find(|b| !b.device && server.graph.block(&b.name).is_some())
        .unwrap();
    b.deadline_ticks = u64::MAX;
    let name = b.name.clone();
    let e = hil::plan(&server, &h, &[]).err().unwrap();
    assert!(e.contains(&format!("block `{name}`")), "{e}");
}

/// A peer (or anyone who can send from its address with its session number) that sends
/// the first chunks of ever more samples, each claiming the largest size, cannot make
/// a HIL side hold more than its bounds per window: the excess is dropped and counted
/// (`over_limit`), and the window that never completes ends in the link's timeout.
#[test]
fn a_peer_cannot_grow_a_hil_link_without_bound() {
    use dart::hil::link::{Link, LinkError, MAX_WINDOW_BYTES, MAX_WINDOW_SAMPLES, NetFaults};
    use dart::hil::proto::{self, Data, Header, Kind};
    use std::net::UdpSocket;
    use std::time::Duration;
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").unwrap();
    dart::hil::link::size_buffers(&a, 8 << 20);
    let session = 77;
    let mut link = Link::new(
        a.try_clone().unwrap(),
        b.local_addr().unwrap(),
        session,
        Duration::from_millis(500),
        NetFaults::default(),
        1,
    );
    // each datagram: chunk 0 of a sample of the largest size, a new index each time
    let per_window = MAX_WINDOW_BYTES / proto::MAX_SAMPLE;
    assert!(per_window < MAX_WINDOW_SAMPLES);
    let sent = 40u32;
    let first = vec![0xAB; proto::MAX_CHUNK];
    for i in 0..sent {
        let mut p = Vec::new();
        Data {
            channel: 0,
            chunk: 0,
            chunks: u16::MAX,
            index: i,
            len: proto::MAX_SAMPLE as u32,
            tick: 0,
            bytes: &first,
        }
        .encode(&mut p);
        let mut dg = Vec::new();
        let h = Header {
            kind: Kind::Data,
            session,
            seq: i,
            window: 0,
        };
        proto::encode(&h, &p, &mut dg);
        b.send_to(&dg, a.local_addr().unwrap()).unwrap();
    }
    let r = link.exchange(0, &[], false, 1);
    assert!(matches!(r, Err(LinkError::Timeout { .. })), "{r:?}");
    let c = &link.counters;
    assert_eq!(c.over_limit, u64::from(sent) - per_window as u64, "{c:?}");
    assert!(c.dropped_bad() >= c.over_limit);
}

/// `dart log merge` holds every input in memory and writes one log that must be read
/// again: inputs larger than a log may be together are refused before any is read.
#[test]
fn log_merge_bounds_its_inputs_together() {
    let (a, b) = (tmp("merge-a.mcap"), tmp("merge-b.mcap"));
    for p in [&a, &b] {
        // sparse: no disk used, no byte read
        std::fs::File::create(p)
            .unwrap()
            .set_len(600 << 20)
            .unwrap();
    }
    let out = tmp("merged.mcap");
    refused(
        &["log", "merge", s(&a), s(&b), "-o", s(&out)],
        &format!(
            "dart log merge: the logs up to {} hold 1200 MiB together, more than the 1 GiB a log may have",
            b.display()
        ),
    );
    assert!(!out.exists(), "nothing written");
    let _ = (std::fs::remove_file(&a), std::fs::remove_file(&b));
}

/// `dart sim --fault` at or after the end of the run would be reported "not detected"
/// for a fault that never happened: refused.
#[test]
fn a_fault_after_the_end_of_the_run_is_refused() {
    refused(
        &["sim", "--duration", "5", "--fault", "imu-nan@100"],
        "--fault imu-nan@100: starts after the run ends (--duration 5): it would never happen",
    );
    refused(
        &[
            "sim",
            "--duration",
            "5",
            "--fault",
            "takeover@1+2",
            "--fault",
            "occlusion@5",
        ],
        "--fault occlusion@5: starts after the run ends",
    );
}

/// A timeout of 1e300 s is no `Duration`: `dart run --sim --sim-timeout 1e300`
/// panicked, `dart sim-server --timeout 1e300` would have when a drone came.
#[test]
fn huge_hil_timeouts_are_refused_not_a_panic() {
    refused(
        &[
            "run",
            "dart2_drone",
            "--lockstep",
            "--duration",
            "1",
            "--sim",
            "127.0.0.1:1",
            "--sim-timeout",
            "1e300",
        ],
        "--sim-timeout 1e300: at most 86400 s (a day)",
    );
    refused(
        &["sim-server", "--timeout", "1e300"],
        "--timeout 1e300: at most 86400 s",
    );
    refused(
        &["sim-server", "--timeout", "NaN"],
        "--timeout NaN: must be a positive number of seconds",
    );
}
