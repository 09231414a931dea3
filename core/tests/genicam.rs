//! `genicam:` against aravis's fake GigE Vision camera (`arv-fake-gv-camera-0.8` from Debian's
//! `aravis-tools`) on 127.0.0.1: the region and pixel format set, frames delivered in order with the
//! camera's ids and timestamps, the link's counts; an unknown camera is a clear error. Built only with
//! `--features genicam`; skipped (and saying so) where the fake camera is not installed.

#![cfg(feature = "genicam")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, reason = "tests fail loudly")]

use std::process::{Child, Command};

use millpose_core::sources::uri::{Role, SourceUri};

struct FakeCamera(Child);

impl Drop for FakeCamera {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn frames_come_from_the_fake_camera_with_its_region_ids_and_times() {
    let Ok(child) = Command::new("arv-fake-gv-camera-0.8").args(["-i", "127.0.0.1"]).spawn() else {
        eprintln!("skipped: arv-fake-gv-camera-0.8 is not installed (apt-get install aravis-tools)");
        return;
    };
    let _fake = FakeCamera(child);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let uri =
        SourceUri::parse("genicam:Aravis-Fake-GV01?width=640&height=480&fps=50&timeout_s=2", Role::Camera)
            .unwrap();
    let mut camera = millpose_core::wire::open_camera(&uri).unwrap();
    let mut frames = Vec::new();
    while frames.len() < 25 {
        let Some(frame) = camera.next_frame().unwrap() else {
            panic!("the stream ended after {} frames: {:?}", frames.len(), camera.link_report());
        };
        frames.push(frame);
    }
    for f in &frames {
        assert_eq!((f.image.width, f.image.height, f.image.data.len()), (640, 480, 640 * 480));
    }
    for w in frames.windows(2) {
        assert!(
            w[1].index > w[0].index && w[1].time_s > w[0].time_s && w[1].device_time_s > w[0].device_time_s
        );
    }
    // 50 frames/s: 20 ms apart on the camera's clock (ids skipped are counted dropped).
    let span = frames[24].device_time_s - frames[0].device_time_s;
    let steps = (frames[24].index - frames[0].index) as f64;
    assert!((span / steps - 0.02).abs() < 0.002, "{span} s over {steps} frames");
    let report = camera.link_report().unwrap();
    assert!(report.counts["frames"] >= 25, "{report:?}");
    assert_eq!(report.counts.get("dropped").copied().unwrap_or(0), (steps as u64) - 24, "{report:?}");
    drop(camera);

    let missing = SourceUri::parse("genicam:No-Such-Camera?timeout_s=1", Role::Camera).unwrap();
    let e = millpose_core::wire::open_camera(&missing).unwrap().next_frame().unwrap_err().to_string();
    assert!(e.contains("genicam:No-Such-Camera") && e.contains("cannot open"), "{e}");
    let e = millpose_core::wire::open_camera(
        &SourceUri::parse("genicam:Aravis-Fake-GV01?width=9000&height=480", Role::Camera).unwrap(),
    )
    .unwrap()
    .next_frame()
    .unwrap_err()
    .to_string();
    assert!(e.contains("does not fit"), "{e}");
}
