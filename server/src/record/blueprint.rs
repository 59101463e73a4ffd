//! The layout a recording opens with, in the desktop viewer or the console's web viewer: the
//! tip video (H.264, or the JPEG frames) with its track box beside the event log, the pressures (measured and set) above
//! the servo's image error, and the arm in 3D with the tracker's tip.

use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, Spatial3DView, TextLogView, TimeSeriesView, Vertical};

/// The softarm layout, for a recording whose camera is in `codec`.
pub fn layout(codec: super::video::VideoCodec) -> Blueprint {
    // With H.264 the stills (one a second) would cover the video: the view shows the video.
    let camera = match codec {
        super::video::VideoCodec::H264 => vec!["/camera/video", "/camera/track"],
        super::video::VideoCodec::Jpeg => vec!["/camera/**"],
    };
    let video = Vertical::new([
        Spatial2DView::new("tip camera")
            .with_origin("/camera")
            .with_contents(camera)
            .into(),
        TextLogView::new("events").with_origin("/events").into(),
    ])
    .with_row_shares([3.0, 1.0]);
    let plots = Vertical::new([
        TimeSeriesView::new("pressure (Pa)").with_origin("/pressure").into(),
        TimeSeriesView::new("servo error (px)").with_origin("/servo").into(),
    ]);
    let arm = Spatial3DView::new("arm")
        .with_origin("/")
        .with_contents(["/robot/**", "/tracker/**"]);
    Blueprint::new(Horizontal::new([video.into(), plots.into(), arm.into()]).with_column_shares([1.2, 1.0, 1.0]))
        .with_auto_views(false)
}
