//! `--windows` for real: a live OpenCV window on a private Xvfb server, checked on the
//! server's framebuffer (Xvfb `-fbdir` keeps it as an XWD file). Skipped, with the
//! reason printed, when `Xvfb` is not installed (`apt-get install xvfb`).
//! One test in this binary: it sets `DISPLAY` for the whole process.

use dart_framework::msg::{FRAME_SIZE, FlightMode};
use dart_vision::display::{LiveWindow, Overlay, Telemetry};
use opencv::core::{CV_8UC3, Mat, Scalar};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

struct Xvfb {
    child: Child,
    fbdir: std::path::PathBuf,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.fbdir);
    }
}

/// Starts Xvfb on a free display (`-displayfd`); None if it is not installed.
fn xvfb() -> Option<(Xvfb, String)> {
    let fbdir = std::env::temp_dir().join(format!("dart-xvfb-{}", std::process::id()));
    std::fs::create_dir_all(&fbdir).ok()?;
    let child = Command::new("Xvfb")
        .args([
            "-displayfd",
            "1",
            "-screen",
            "0",
            "800x800x24",
            "-nolisten",
            "tcp",
        ])
        .arg("-fbdir")
        .arg(&fbdir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let mut x = Xvfb { child, fbdir };
    let mut line = String::new();
    BufReader::new(x.child.stdout.take()?)
        .read_line(&mut line)
        .ok()?;
    let n: u32 = line.trim().parse().ok()?;
    Some((x, format!(":{n}")))
}

/// The screen as RGB rows, from the XWD file of Xvfb (32 bits per pixel, ZPixmap).
fn screenshot(x: &Xvfb) -> (usize, usize, Vec<[u8; 3]>) {
    let b = std::fs::read(x.fbdir.join("Xvfb_screen0")).unwrap();
    let f = |i: usize| u32::from_be_bytes(b[4 * i..4 * i + 4].try_into().unwrap()) as usize;
    let (header, w, h, order, bpp, stride, ncolors) = (f(0), f(4), f(5), f(7), f(11), f(12), f(19));
    let (rm, gm, bm) = (f(14) as u32, f(15) as u32, f(16) as u32);
    assert_eq!(bpp, 32, "XWD bits per pixel");
    let start = header + 12 * ncolors;
    let mut px = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let o = start + y * stride + 4 * x;
            let raw: [u8; 4] = b[o..o + 4].try_into().unwrap();
            let v = if order == 0 {
                u32::from_le_bytes(raw)
            } else {
                u32::from_be_bytes(raw)
            };
            let c = |m: u32| ((v & m) >> m.trailing_zeros()) as u8;
            px.push([c(rm), c(gm), c(bm)]);
        }
    }
    (w, h, px)
}

#[test]
fn live_window_shows_the_frame_on_xvfb() {
    let Some((x, display)) = xvfb() else {
        println!("SKIPPED live_window_shows_the_frame_on_xvfb: Xvfb is not installed");
        return;
    };
    unsafe {
        std::env::set_var("DISPLAY", &display);
        std::env::remove_var("WAYLAND_DISPLAY");
    }
    // a uniform grey frame (BGR 200) with the overlay drawn on it
    let n = FRAME_SIZE as i32;
    let mut img = Mat::new_rows_cols_with_default(n, n, CV_8UC3, Scalar::all(200.0)).unwrap();
    let t = Telemetry {
        mode: Some(FlightMode {
            autonomous: true,
            mission: false,
        }),
        ..Default::default()
    };
    Overlay::default().draw(&t, &mut img).unwrap();
    let mut w = LiveWindow::open("dart display test").unwrap();
    w.show(&img).unwrap();
    let (mut grey, mut green) = (0, 0);
    for _ in 0..100 {
        w.pump(20).unwrap();
        let (sw, sh, px) = screenshot(&x);
        assert_eq!((sw, sh), (800, 800));
        grey = px.iter().filter(|p| **p == [200, 200, 200]).count();
        green = px
            .iter()
            .filter(|p| p[1] > 200 && p[0] < 60 && p[2] < 60)
            .count();
        if grey > 0 && green > 0 && grey > (n * n) as usize * 8 / 10 {
            break;
        }
    }
    println!("on screen: {grey} grey frame pixels, {green} overlay pixels");
    // the window shows the frame: most of its 660x660 pixels, and the green text
    assert!(
        grey > (n * n) as usize * 8 / 10,
        "{grey} grey pixels on screen"
    );
    assert!(green > 200, "{green} overlay pixels on screen");
    assert_eq!(w.frames, 1);
    drop(w);
}
