//! OpenCV capture behind the rig's `Camera` trait: from a video file the test writes with
//! OpenCV, and from an MJPEG-over-HTTP server in the test that drops and comes back.
#![allow(clippy::unwrap_used)]

use opencv::core::{Mat, Point, Scalar, Size, Vector, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use softarm_hardware::rig::{Camera, Frame, RealClock, RigError};
use softarm_server::capture::{CameraConfig, CaptureCamera};
use std::io::{Read, Write};
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A 320x240 image: a white square on blue whose place depends on `i`.
fn picture(i: i32) -> Mat {
    let mut m = Mat::new_rows_cols_with_default(240, 320, CV_8UC3, Scalar::new(200.0, 60.0, 20.0, 0.0)).unwrap();
    let x = 20 + (i * 7) % 250;
    imgproc::rectangle_points(
        &mut m,
        Point::new(x, 100),
        Point::new(x + 40, 140),
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    m
}

fn config(source: String) -> CameraConfig {
    CameraConfig {
        source,
        width: 640,
        height: 480,
        fps: 30.0,
        fisheye: None,
        timeout_s: 0.5,
    }
}

/// Grabs for `seconds`; returns the frames that arrived and the last error, if any.
fn grab_for(camera: &mut CaptureCamera, seconds: f64) -> (Vec<Frame>, Option<RigError>) {
    let mut frame = Frame::default();
    let (mut frames, mut error) = (Vec::new(), None);
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < seconds {
        match camera.grab(&mut frame) {
            Ok(true) => frames.push(frame.clone()),
            Ok(false) => {}
            Err(e) => error = Some(e),
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (frames, error)
}

#[test]
fn a_video_file_plays_at_its_rate_at_the_configured_size_and_loops() {
    let dir = std::env::temp_dir().join(format!("softarm-capture-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tip.avi");
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut writer =
        videoio::VideoWriter::new(path.to_str().unwrap(), fourcc, 30.0, Size::new(320, 240), true).unwrap();
    assert!(writer.is_opened().unwrap());
    for i in 0..15 {
        writer.write(&picture(i)).unwrap();
    }
    writer.release().unwrap();

    let mut camera = CaptureCamera::start(config(path.display().to_string()), Arc::new(RealClock::new())).unwrap();
    assert_eq!(camera.size(), (640, 480));
    let (frames, error) = grab_for(&mut camera, 1.5);
    assert!(error.is_none(), "{error:?}");
    // 15 frames at 30 fps, played twice and more in 1.5 s: the file loops.
    assert!(frames.len() >= 25, "{} frames", frames.len());
    let f = frames.last().unwrap();
    assert_eq!((f.width, f.height, f.rgb.len()), (640, 480, 640 * 480 * 3));
    // Blue on the wire is blue here: the frames are RGB.
    let corner = &f.rgb[0..3];
    assert!(corner[0] < 60 && corner[2] > 150, "{corner:?}");
    assert!(frames.windows(2).all(|w| w[1].seq > w[0].seq));
}

/// Serves `/video.mjpg` as multipart JPEG while `up`; while not, refuses to stream. The JPEGs
/// are made up front: the server's threads never call OpenCV, which may be torn down at exit.
fn mjpeg_server(up: Arc<AtomicBool>) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let jpegs: Arc<Vec<Vec<u8>>> = Arc::new(
        (0..30)
            .map(|i| {
                let mut jpeg = Vector::<u8>::new();
                imgcodecs::imencode(".jpg", &picture(i), &mut jpeg, &Vector::new()).unwrap();
                jpeg.to_vec()
            })
            .collect(),
    );
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let (up, jpegs) = (up.clone(), jpegs.clone());
            std::thread::spawn(move || {
                let mut request = [0u8; 1024];
                let _ = stream.read(&mut request);
                if !up.load(Ordering::Acquire) {
                    return;
                }
                let _ = stream.write_all(b"HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\nCache-Control: no-cache\r\n\r\n");
                let mut i = 0;
                while up.load(Ordering::Acquire) {
                    let jpeg = &jpegs[i % jpegs.len()];
                    let head = format!(
                        "--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
                        jpeg.len()
                    );
                    if stream
                        .write_all(head.as_bytes())
                        .and_then(|()| stream.write_all(jpeg))
                        .and_then(|()| stream.write_all(b"\r\n"))
                        .is_err()
                    {
                        return;
                    }
                    i += 1;
                    std::thread::sleep(Duration::from_millis(33));
                }
                // Dropped: the connection closes mid-stream.
            });
        }
    });
    port
}

#[test]
fn an_mjpeg_stream_that_drops_is_a_camera_error_and_capture_reconnects_on_its_own() {
    let up = Arc::new(AtomicBool::new(true));
    let port = mjpeg_server(up.clone());
    let mut camera = CaptureCamera::start(
        config(format!("http://127.0.0.1:{port}/video.mjpg")),
        Arc::new(RealClock::new()),
    )
    .unwrap();
    let (frames, _) = grab_for(&mut camera, 3.0);
    assert!(frames.len() >= 20, "{} frames from the stream", frames.len());

    up.store(false, Ordering::Release);
    let (_, error) = grab_for(&mut camera, 2.0);
    assert!(error.is_some(), "a stream that stopped must be an error");

    up.store(true, Ordering::Release);
    let t = Instant::now();
    let mut frame = frames.last().unwrap().clone();
    loop {
        if let Ok(true) = camera.grab(&mut frame) {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "capture did not reconnect");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (again, error) = grab_for(&mut camera, 1.0);
    assert!(
        again.len() >= 10 && error.is_none(),
        "{} frames, {error:?}",
        again.len()
    );
    // Stop the stream and the capture thread before the process exits.
    up.store(false, Ordering::Release);
    drop(camera);
}
