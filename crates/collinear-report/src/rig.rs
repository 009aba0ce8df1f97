//! The report of a rig calibration (a [`RigResult`], `rig.json`): one self-contained HTML page
//! like the single-camera report, made from the rig file alone.
//!
//! Frames (a_from_b maps points of b into a): world = the target frame; rig = camera 0's frame
//! (x right, y down, z forward). The top view looks at the rig's x-z plane from above (from -y,
//! as y points down): x right, z up the page. Translations are in the rig file's units.

use std::fmt::Write as _;
use std::path::Path;

use collinear_camera::Camera;
use collinear_geom::rotation::matrix_to_angle_axis;
use collinear_geom::transform::Rigid3;
use collinear_io::{parse_target_spec, RigCameraRecord, RigResult, Warning};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::html::{absent, escape, figure, sig, table, value_with_sigma};
use crate::numbers::{parameter_table, warning_list};
use crate::plots::{distortion_field, distortion_profile, rms_bars, RmsBar, PALETTE, PLOT_WIDTH};
use crate::svg::{Margins, Plot};
use crate::{check_pixel_pitch, page, ReportError, ReportOptions};

/// The `data-plot` names of the rig report's figures: the top view and the per-image RMS once,
/// the distortion plots once per camera whose model the report can rebuild.
pub const RIG_PLOT_NAMES: [&str; 4] = [
    "rig-top-view",
    "rig-per-image-rms",
    "distortion-profile",
    "distortion-field",
];

/// An image far above the others: more than this times the overall RMS (as the single-camera
/// report's per-image chart marks them).
const HIGH_RMS_FACTOR: f64 = 2.0;

/// Colour of camera `k` in every plot of the page.
fn camera_colour(k: usize) -> &'static str {
    PALETTE[k % PALETTE.len()]
}

/// The camera's name as the page shows it: "k (name)", or "k" for an unnamed camera.
fn camera_label(rig: &RigResult, k: usize) -> String {
    match rig.cameras.get(k) {
        Some(c) if !c.name.is_empty() => format!("{k} ({})", c.name),
        Some(_) => k.to_string(),
        None => format!("{k} (not in the file)"),
    }
}

/// The rig report as one HTML document. Options used: `title` (empty: derived from the camera
/// names) and `pixel_pitch_mm` (the photogrammetric view of every camera, so only right when
/// the cameras share a sensor type); the rig file has no per-point residuals, so there are no
/// reprojection overlays.
pub fn render_rig_report(rig: &RigResult, options: &ReportOptions) -> Result<String, ReportError> {
    check_pixel_pitch(options)?;
    let names: Vec<String> = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(k, c)| match c.name.as_str() {
            "" => format!("camera {k}"),
            n => n.to_string(),
        })
        .collect();
    let title = if !options.title.is_empty() {
        options.title.clone()
    } else if names.is_empty() {
        "collinear rig calibration".to_string()
    } else {
        format!("collinear rig calibration: {}", names.join(" + "))
    };
    let cameras: Vec<Result<Camera, String>> =
        rig.cameras.iter().map(|c| c.camera.to_camera()).collect();
    let mut sections: Vec<(String, String, String)> = vec![
        (
            "warnings".into(),
            "Warnings".into(),
            warnings(rig, &cameras),
        ),
        ("summary".into(), "Summary".into(), summary(rig)),
        (
            "pairs".into(),
            "Relative poses of the cameras".into(),
            pairs(rig),
        ),
        (
            "top-view".into(),
            "The rig seen from above".into(),
            top_view(rig, &cameras),
        ),
        (
            "images".into(),
            "Per-image RMS by frame".into(),
            per_image(rig),
        ),
    ];
    for (k, (record, camera)) in rig.cameras.iter().zip(&cameras).enumerate() {
        sections.push((
            format!("camera-{k}"),
            format!("Camera {}", camera_label(rig, k)),
            camera_section(rig, k, record, camera.as_ref().ok(), options.pixel_pitch_mm),
        ));
    }
    sections.push(("rejected".into(), "Rejected points".into(), rejected(rig)));
    Ok(page(
        &title,
        &sections,
        "Made by collinear from the rig result file alone. Rig frame: camera 0's (x right, y \
         down, z forward). Pixel coordinates: (0, 0) is the centre of the top-left pixel, u \
         right, v down.",
    ))
}

/// Renders the rig report and writes it to `path` whole or not at all.
pub fn write_rig_report(
    path: &Path,
    rig: &RigResult,
    options: &ReportOptions,
) -> Result<(), ReportError> {
    let html = render_rig_report(rig, options)?;
    collinear_io::write_atomic(path, html.as_bytes())
        .map_err(|e| ReportError::Invalid(e.to_string()))
}

fn warning(code: &str, message: String, remedy: &str) -> Warning {
    Warning {
        code: code.to_string(),
        message,
        remedy: remedy.to_string(),
    }
}

/// A rotation matrix from a row-major 3 x 3 array, if it is one (orthonormal to 1e-6 with
/// determinant +1: the file stores 17 digits, so anything further off was not written as a
/// rotation).
fn rotation_of(rows: &[f64; 9]) -> Option<Matrix3<f64>> {
    let r = Matrix3::from_row_slice(rows);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    (off < 1e-6 && r.determinant() > 0.0).then_some(r)
}

/// `cam_from_rig` of camera `k`, when its numbers are finite.
fn cam_from_rig(record: &RigCameraRecord) -> Option<Rigid3> {
    let p = &record.cam_from_rig;
    p.angle_axis
        .iter()
        .chain(&p.translation)
        .all(|v| v.is_finite())
        .then(|| Rigid3::from(p))
}

/// What the report finds worth saying first: the rig file has no warnings of its own, so
/// these are checks of its numbers.
fn warnings(rig: &RigResult, cameras: &[Result<Camera, String>]) -> String {
    let mut list = Vec::new();
    if rig.cameras.is_empty() {
        list.push(warning(
            "rig-no-cameras",
            "The rig file has no cameras.".into(),
            "Re-run collinear calibrate --rig; the file is incomplete.",
        ));
    }
    for (k, camera) in cameras.iter().enumerate() {
        if let Err(e) = camera {
            list.push(warning(
                "rig-camera-model",
                format!(
                    "Camera {}: its lens model \"{}\" could not be rebuilt ({e}); its \
                     distortion plots are left out.",
                    camera_label(rig, k),
                    rig.cameras[k].camera.model
                ),
                "Make the report with the collinear version that wrote the file.",
            ));
        }
    }
    if let Some(c0) = rig.cameras.first() {
        let p = &c0.cam_from_rig;
        let off = p
            .angle_axis
            .iter()
            .chain(&p.translation)
            .fold(0.0f64, |m, v| m.max(v.abs()));
        if off.is_nan() || off >= 1e-9 {
            list.push(warning(
                "rig-frame",
                "Camera 0's cam_from_rig is not the identity, so the rig frame is not camera \
                 0's as the format says; the top view draws the poses as stored."
                    .into(),
                "Check the program that wrote the file.",
            ));
        }
    }
    let finite_rms: Vec<(usize, f64)> = rig
        .cameras
        .iter()
        .enumerate()
        .filter(|(_, c)| c.rms_px.is_finite() && c.rms_px > 0.0)
        .map(|(k, c)| (k, c.rms_px))
        .collect();
    if let Some(&(best, best_rms)) = finite_rms.iter().min_by(|a, b| a.1.total_cmp(&b.1)) {
        for &(k, rms) in &finite_rms {
            if rms > HIGH_RMS_FACTOR * best_rms {
                list.push(warning(
                    "rig-camera-rms",
                    format!(
                        "Camera {}'s RMS ({} px) is more than {HIGH_RMS_FACTOR} times camera \
                         {}'s ({} px).",
                        camera_label(rig, k),
                        sig(rms, 3),
                        camera_label(rig, best),
                        sig(best_rms, 3)
                    ),
                    "Look at its images (focus, motion blur, detection) and at its lens model; \
                     the pair's pose is only as good as its worse camera.",
                ));
            }
        }
    }
    for k in 1..rig.cameras.len() {
        if rig.pair(0, k).is_none() {
            list.push(warning(
                "rig-pair-missing",
                format!(
                    "The file has no relative pose of cameras 0 and {}.",
                    camera_label(rig, k)
                ),
                "Re-run collinear calibrate --rig; the file is incomplete.",
            ));
        }
    }
    for (k, _) in rig.cameras.iter().enumerate() {
        let left_out = rig
            .images
            .iter()
            .filter(|i| i.camera == k && i.num_points == 0)
            .count();
        if left_out > 0 {
            list.push(warning(
                "rig-images-left-out",
                format!(
                    "{left_out} image(s) of camera {} were left out of the adjustment.",
                    camera_label(rig, k)
                ),
                "An image counts only when its frame has the target found by another camera \
                 too; capture the target where the cameras see it at the same time.",
            ));
        }
    }
    let strangers = rig
        .images
        .iter()
        .filter(|i| i.camera >= rig.cameras.len())
        .count();
    if strangers > 0 {
        list.push(warning(
            "rig-image-camera",
            format!(
                "{strangers} image(s) name a camera index the file does not have; they are \
                 drawn grey."
            ),
            "Check the program that wrote the file.",
        ));
    }
    if !(rig.sigma0.is_finite() && rig.rms_px.is_finite()) {
        list.push(warning(
            "rig-statistics",
            "sigma0 or the RMS in the file is not a number.".into(),
            "The adjustment did not converge; look at the calibration's messages.",
        ));
    }
    warning_list(&list)
}

/// The headline numbers.
fn summary(rig: &RigResult) -> String {
    let used = rig.images.iter().filter(|i| i.num_points > 0).count();
    let points: usize = rig.cameras.iter().map(|c| c.num_points).sum();
    let rejected: usize = rig.cameras.iter().map(|c| c.rejected.len()).sum();
    let mut rows = Vec::new();
    if !rig.target.is_empty() {
        rows.push(vec!["target".to_string(), rig.target.clone()]);
    }
    if !rig.mode.is_empty() {
        rows.push(vec!["mode".to_string(), rig.mode.clone()]);
    }
    for (k, c) in rig.cameras.iter().enumerate() {
        rows.push(vec![
            format!("camera {}", camera_label(rig, k)),
            format!(
                "{}, {} x {} px, {} images, RMS {} px",
                c.camera.model,
                c.camera.image_size.width,
                c.camera.image_size.height,
                c.num_images,
                sig(c.rms_px, 3)
            ),
        ]);
    }
    rows.extend([
        vec!["frames adjusted".to_string(), rig.frames.len().to_string()],
        vec![
            "images used".to_string(),
            format!("{used} of {}", rig.images.len()),
        ],
        vec!["observations".to_string(), points.to_string()],
        vec![
            "RMS reprojection error".to_string(),
            format!("{} px", sig(rig.rms_px, 4)),
        ],
        vec!["sigma0 (a posteriori)".to_string(), sig(rig.sigma0, 4)],
        vec!["redundancy".to_string(), rig.redundancy.to_string()],
        vec!["points rejected".to_string(), rejected.to_string()],
    ]);
    if !rig.units.is_empty() {
        rows.push(vec!["object-space units".to_string(), rig.units.clone()]);
    }
    table(&["", ""], &rows, &[])
}

/// "a +- s" with both shown to the decimal of the sigma.
fn plus_minus(value: f64, sigma: f64) -> String {
    let (v, s) = value_with_sigma(value, sigma);
    if s == "fixed" {
        v
    } else {
        format!("{v} ± {s}")
    }
}

/// The pair table: baseline, rotation angle, T, R as angle-axis, each with its sigma.
fn pairs(rig: &RigResult) -> String {
    if rig.pairs.is_empty() {
        return absent("Relative poses: the rig file has no pairs section.");
    }
    let u = if rig.units.is_empty() {
        "target units"
    } else {
        rig.units.as_str()
    };
    let mut notes = Vec::new();
    let rows: Vec<Vec<String>> = rig
        .pairs
        .iter()
        .map(|p| {
            let [a, b] = p.cameras;
            let who = format!("{} → {}", camera_label(rig, a), camera_label(rig, b));
            // Standard deviations of (angle-axis, T) from the covariance's diagonal.
            let sd: Option<Vec<f64>> = (p.covariance.len() == 36).then(|| {
                (0..6)
                    .map(|i| p.covariance[i * 7].max(0.0).sqrt())
                    .collect()
            });
            if sd.is_none() {
                notes.push(format!(
                    "Pair {who}: the covariance has {} values instead of 36, so T has no sigmas.",
                    p.covariance.len()
                ));
            }
            let sd_t = |i: usize| sd.as_ref().map_or(f64::NAN, |s| s[3 + i]);
            let t = (0..3)
                .map(|i| plus_minus(p.translation[i], sd_t(i)))
                .collect::<Vec<_>>()
                .join(", ");
            let r = match rotation_of(&p.rotation) {
                Some(r) => {
                    let aa = matrix_to_angle_axis(&r);
                    let angle = aa.norm();
                    if angle > 0.0 {
                        let axis = aa / angle;
                        format!(
                            "{}° about ({:.4}, {:.4}, {:.4})",
                            sig(angle.to_degrees(), 4),
                            axis.x,
                            axis.y,
                            axis.z
                        )
                    } else {
                        "identity".to_string()
                    }
                }
                None => {
                    notes.push(format!(
                        "Pair {who}: R in the file is not a rotation (not orthonormal with \
                         determinant +1)."
                    ));
                    "not a rotation".to_string()
                }
            };
            vec![
                who,
                plus_minus(p.baseline, p.baseline_sigma),
                plus_minus(p.rotation_deg, p.rotation_sigma_deg),
                format!("({t})"),
                r,
            ]
        })
        .collect();
    let mut out = table(
        &[
            "cameras a → b",
            &format!("baseline |T| ({u})"),
            "rotation angle (deg)",
            &format!("T ({u})"),
            "R as angle-axis",
        ],
        &rows,
        &[],
    );
    for n in &notes {
        out.push_str(&absent(n));
    }
    out.push_str(
        "<p class=\"note\">Each row is cam_b_from_cam_a: X_b = R X_a + T (OpenCV's \
         stereoCalibrate R and T for a = 0, b = 1); ± one standard deviation (a posteriori). \
         The angle-axis is R's rotation angle and unit axis in camera a's frame.</p>",
    );
    out
}

/// The board outline (corners of the points' bounding box, board frame, z = 0) from the
/// target spec, in the rig file's units; `None` when the spec is a file name or its units
/// differ in a way that cannot be converted.
fn board_outline(rig: &RigResult) -> Option<[Vector3<f64>; 4]> {
    let (geometry, units) = parse_target_spec(&rig.target).ok()?;
    let scale = match (units.as_str(), rig.units.as_str()) {
        (a, b) if a == b => 1.0,
        ("mm", "m") => 1e-3,
        ("m", "mm") => 1e3,
        _ => return None,
    };
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for id in 0..geometry.num_points() {
        if let Some([x, y, _]) = geometry.point_in_board(id) {
            lo = lo.inf(&Vector2::new(x, y));
            hi = hi.sup(&Vector2::new(x, y));
        }
    }
    (lo.x.is_finite() && hi.x.is_finite()).then(|| {
        [
            Vector3::new(lo.x, lo.y, 0.0) * scale,
            Vector3::new(hi.x, lo.y, 0.0) * scale,
            Vector3::new(hi.x, hi.y, 0.0) * scale,
            Vector3::new(lo.x, hi.y, 0.0) * scale,
        ]
    })
}

/// The rays of the left and right edge pixels at mid-height of a camera, in its own frame.
fn edge_rays(camera: &Camera) -> Option<[Vector3<f64>; 2]> {
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    let ray = |u: f64| {
        camera
            .unproject_normalized(&Vector2::new(u, 0.5 * h - 0.5))
            .ok()
            .map(|xy| Vector3::new(xy.x, xy.y, 1.0).normalize())
    };
    Some([ray(-0.5)?, ray(w - 0.5)?])
}

/// Top view (x-z plane of the rig frame) of the camera centres, their viewing directions and
/// fields of view, and the board of every frame.
fn top_view(rig: &RigResult, cameras: &[Result<Camera, String>]) -> String {
    struct Drawn {
        k: usize,
        centre: Vector3<f64>,
        axis: Vector3<f64>,
        edges: Option<[Vector3<f64>; 2]>,
    }
    let drawn: Vec<Drawn> = rig
        .cameras
        .iter()
        .enumerate()
        .filter_map(|(k, record)| {
            let pose = cam_from_rig(record)?;
            let rig_from_cam = pose.rotation.transpose();
            Some(Drawn {
                k,
                centre: pose.center(),
                axis: rig_from_cam * Vector3::z(),
                edges: cameras
                    .get(k)
                    .and_then(|c| c.as_ref().ok())
                    .and_then(edge_rays)
                    .map(|[l, r]| [rig_from_cam * l, rig_from_cam * r]),
            })
        })
        .collect();
    if drawn.is_empty() {
        return absent(
            "Top view of the rig: the file has no camera with a finite cam_from_rig pose.",
        );
    }
    let outline = board_outline(rig);
    let mut bad_frames = Vec::new();
    // Each board as the rig-frame points to draw: its outline, or its origin alone.
    let boards: Vec<(String, Vec<Vector3<f64>>)> = rig
        .frames
        .iter()
        .filter_map(|f| {
            let p = &f.rig_from_world;
            if !p
                .angle_axis
                .iter()
                .chain(&p.translation)
                .all(|v| v.is_finite())
            {
                bad_frames.push(f.key.clone());
                return None;
            }
            let pose = Rigid3::from(p);
            let pts = match &outline {
                Some(corners) => corners.iter().map(|c| pose.apply(c)).collect(),
                None => vec![pose.translation],
            };
            Some((f.key.clone(), pts))
        })
        .collect();
    let all: Vec<Vector3<f64>> = drawn
        .iter()
        .map(|d| d.centre)
        .chain(boards.iter().flat_map(|(_, p)| p.iter().copied()))
        .collect();
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for p in &all {
        lo = lo.inf(&Vector2::new(p.x, p.z));
        hi = hi.sup(&Vector2::new(p.x, p.z));
    }
    let span = (hi - lo).max().max(f64::MIN_POSITIVE);
    // Arrows and field-of-view lines an eighth of the scene long, at least twice the widest
    // baseline, so that a rig seen alone (no boards) still shows where its cameras look.
    let baseline = drawn
        .iter()
        .map(|d| (d.centre - drawn[0].centre).norm())
        .fold(0.0, f64::max);
    let reach = (0.12 * span).max(2.0 * baseline).max(f64::MIN_POSITIVE);
    // Edge rays are unit vectors: drawn `reach` long, however wide the lens (a fisheye's
    // edge rays run nearly sideways).
    for d in &drawn {
        let ends = std::iter::once(d.axis).chain(d.edges.iter().flatten().copied());
        for e in ends {
            let tip = d.centre + reach * e;
            lo = lo.inf(&Vector2::new(tip.x, tip.z));
            hi = hi.sup(&Vector2::new(tip.x, tip.z));
        }
    }
    let margins = Margins {
        top: 30.0,
        ..Margins::default()
    };
    let inner_w = PLOT_WIDTH - margins.left - margins.right;
    // One data unit is as long across as up the page (a top view must not stretch), and the
    // plot is at most 560 px high.
    let pad = 0.06 * (hi - lo).max().max(f64::MIN_POSITIVE);
    let (w, h) = (hi.x - lo.x + 2.0 * pad, hi.y - lo.y + 2.0 * pad);
    let per_px = (w / inner_w).max(h / 560.0);
    let inner_h = (h / per_px).max(160.0);
    let (cx, cz) = (0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y));
    let (half_w, half_h) = (0.5 * inner_w * per_px, 0.5 * inner_h * per_px);
    let mut plot = Plot::new(
        PLOT_WIDTH,
        inner_h + margins.top + margins.bottom,
        margins,
        (cx - half_w, cx + half_w),
        (cz - half_h, cz + half_h),
    );
    let label_boards = boards.len() <= 40;
    for (key, pts) in &boards {
        let xz: Vec<(f64, f64)> = pts.iter().map(|p| (p.x, p.z)).collect();
        if xz.len() >= 2 {
            let mut closed = xz.clone();
            closed.push(xz[0]);
            plot.polygon(&xz, "#999", 0.15);
            plot.line(&closed, "#777", 1.0, false);
        }
        let n = xz.len() as f64;
        let (mx, mz) = xz
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, z)| (a + x / n, b + z / n));
        plot.circle(mx, mz, 2.0, "#777", "none");
        if label_boards {
            plot.text(mx, mz, &format!(" {key}"), 9.0, "start", "#555");
        }
    }
    for d in &drawn {
        let colour = camera_colour(d.k);
        if let Some(edges) = &d.edges {
            for e in edges {
                let end = d.centre + reach * e;
                plot.line(
                    &[(d.centre.x, d.centre.z), (end.x, end.z)],
                    colour,
                    1.0,
                    true,
                );
            }
        }
        plot.arrow(d.centre.x, d.centre.z, d.axis.x, d.axis.z, reach, colour);
        let (sx, sy) = plot.at(d.centre.x, d.centre.z);
        // The marker carries its camera index so a test can read the drawing back.
        plot.raw(&format!(
            "<circle data-camera=\"{}\" cx=\"{sx:.2}\" cy=\"{sy:.2}\" r=\"4\" fill=\"{colour}\" \
             stroke=\"#000\"/>",
            d.k
        ));
    }
    let mut lx = plot.margins.left;
    for d in &drawn {
        let label = camera_label(rig, d.k);
        plot.raw(&format!(
            "<rect x=\"{lx}\" y=\"8\" width=\"14\" height=\"10\" fill=\"{}\"/>",
            camera_colour(d.k)
        ));
        plot.screen_text(lx + 18.0, 17.0, &label, 11.0, "start", "#000");
        lx += 30.0 + 6.6 * label.chars().count() as f64;
    }
    let u = if rig.units.is_empty() {
        "target units".to_string()
    } else {
        rig.units.clone()
    };
    plot.axes(&format!("x ({u})"), &format!("z ({u})"));
    let boards_text = match (&outline, boards.len()) {
        (_, 0) => "The file has no adjusted frames, so no boards are drawn.".to_string(),
        (Some(_), n) => format!(
            "Grey: the board of each of the {n} frames (the outline of its points, from the \
             target spec), labelled with its frame key."
        ),
        (None, n) => format!(
            "Grey dots: the target origin of each of the {n} frames (the target \"{}\" is not \
             a spec the report can take the board's size from).",
            rig.target
        ),
    };
    let missing = rig.cameras.len() - drawn.len();
    let mut caption = format!(
        "The rig seen from above (from -y, as y points down): x right, z (camera 0's viewing \
         direction) up the page, equal scales, {u}. Coloured dots: camera centres (camera 0 at \
         the origin); arrows: optical axes; dashed: the rays of the left and right image edges \
         at mid-height (the horizontal field of view). {boards_text}"
    );
    if missing > 0 {
        let _ = write!(
            caption,
            " {missing} camera(s) have a non-finite cam_from_rig and are not drawn."
        );
    }
    if !bad_frames.is_empty() {
        let _ = write!(
            caption,
            " Frames with a non-finite rig_from_world, not drawn: {}.",
            bad_frames.join(", ")
        );
    }
    figure("rig-top-view", &plot.finish(), &caption)
}

/// Per-image RMS bars, grouped by frame, one colour per camera.
fn per_image(rig: &RigResult) -> String {
    if rig.images.is_empty() {
        return absent("Per-image RMS: the rig file has no images.");
    }
    // Frame keys in the adjustment's order, then those of images left out, in file order.
    let mut keys: Vec<&str> = rig.frames.iter().map(|f| f.key.as_str()).collect();
    for im in &rig.images {
        if !keys.contains(&im.frame.as_str()) {
            keys.push(&im.frame);
        }
    }
    let mut bars = Vec::with_capacity(rig.images.len());
    for (g, key) in keys.iter().enumerate() {
        let mut of_frame: Vec<_> = rig.images.iter().filter(|i| i.frame == *key).collect();
        of_frame.sort_by_key(|i| i.camera);
        for im in of_frame {
            let known = im.camera < rig.cameras.len();
            bars.push(RmsBar {
                label: im.name.clone(),
                rms_px: (im.num_points > 0).then_some(im.rms_px),
                colour: if known {
                    camera_colour(im.camera)
                } else {
                    "#999"
                },
                group: g,
                flagged: im.num_points > 0 && im.rms_px > HIGH_RMS_FACTOR * rig.rms_px,
            });
        }
    }
    let legend: Vec<(String, &str)> = (0..rig.cameras.len())
        .map(|k| (camera_label(rig, k), camera_colour(k)))
        .collect();
    let flagged = bars.iter().filter(|b| b.flagged).count();
    let plot = rms_bars(&bars, rig.rms_px, &legend);
    let caption = format!(
        "RMS reprojection error of each image after the joint adjustment, grouped by frame \
         (alternate frames on a grey band), coloured by camera; the dashed line is the overall \
         {} px. Outlined in red ({flagged} image(s)): more than {HIGH_RMS_FACTOR} times the \
         overall RMS. One frame high in every camera: the target moved or bent in that frame; \
         one camera high throughout: its detection or lens model.",
        sig(rig.rms_px, 3)
    );
    figure("rig-per-image-rms", &plot.finish(), &caption)
}

/// One camera: model and why, statistics, its pose in the rig, parameters, distortion.
fn camera_section(
    rig: &RigResult,
    k: usize,
    record: &RigCameraRecord,
    camera: Option<&Camera>,
    pixel_pitch_mm: Option<f64>,
) -> String {
    let mut out = String::new();
    let why = if record.model_choice.is_empty() {
        "It was given, not chosen by model selection.".to_string()
    } else {
        escape(&record.model_choice)
    };
    let _ = write!(
        out,
        "<p>Lens model <strong>{}</strong>. {why}</p>",
        escape(&record.camera.model)
    );
    out.push_str(&table(
        &["", ""],
        &[
            vec![
                "image size".into(),
                format!(
                    "{} x {} px",
                    record.camera.image_size.width, record.camera.image_size.height
                ),
            ],
            vec!["images".into(), record.num_images.to_string()],
            vec!["observations".into(), record.num_points.to_string()],
            vec!["RMS".into(), format!("{} px", sig(record.rms_px, 4))],
            vec!["points rejected".into(), record.rejected.len().to_string()],
        ],
        &[],
    ));
    out.push_str("<h3>Pose in the rig (cam_from_rig)</h3>");
    if k == 0 {
        out.push_str("<p>Camera 0 defines the rig frame: its cam_from_rig is the identity.</p>");
    }
    let u = &rig.units;
    let s = record.cam_from_rig_sigmas;
    let p = &record.cam_from_rig;
    let mut rows: Vec<Vec<String>> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(i, axis)| {
            vec![
                format!("angle-axis {axis} (deg)"),
                plus_minus(p.angle_axis[i].to_degrees(), s[i].to_degrees()),
            ]
        })
        .collect();
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        rows.push(vec![
            format!("translation {axis} ({u})"),
            plus_minus(p.translation[i], s[3 + i]),
        ]);
    }
    if let Some(pose) = cam_from_rig(record) {
        let c = pose.center();
        rows.push(vec![
            format!("centre in the rig frame ({u})"),
            format!("({}, {}, {})", sig(c.x, 5), sig(c.y, 5), sig(c.z, 5)),
        ]);
    }
    out.push_str(&table(&["", "value ± sigma"], &rows, &[]));
    let n = record.cam_from_rig_covariance.len();
    if n != 36 && n != 0 {
        out.push_str(&absent(&format!(
            "The pose's covariance in the file has {n} values instead of 36 (6 x 6)."
        )));
    }
    out.push_str("<h3>Parameters</h3>");
    out.push_str(&parameter_table(
        &record.camera,
        &record.sigmas,
        camera,
        pixel_pitch_mm,
    ));
    out.push_str("<h3>Distortion</h3>");
    match camera {
        Some(c) => {
            out.push_str(&distortion_profile(c));
            out.push_str(&distortion_field(c));
        }
        None => out.push_str(&absent(&format!(
            "Distortion plots: the camera could not be rebuilt (model \"{}\").",
            record.camera.model
        ))),
    }
    out
}

/// The observations each camera's self-calibration removed as gross errors.
fn rejected(rig: &RigResult) -> String {
    if rig.cameras.is_empty() {
        return absent("Rejected points: the rig file has no cameras.");
    }
    let mut out = String::new();
    for (k, c) in rig.cameras.iter().enumerate() {
        let _ = write!(out, "<h3>Camera {}</h3>", escape(&camera_label(rig, k)));
        if c.rejected.is_empty() {
            out.push_str("<p>No observation was removed as a gross error.</p>");
            continue;
        }
        let rows: Vec<Vec<String>> = c
            .rejected
            .iter()
            .map(|r| {
                vec![
                    r.image.clone(),
                    r.id.to_string(),
                    format!("({:.2}, {:.2})", r.observed_px[0], r.observed_px[1]),
                    format!("({:.3}, {:.3})", r.residual_px[0], r.residual_px[1]),
                    sig(r.residual_px[0].hypot(r.residual_px[1]), 3),
                    sig(r.test_value, 4),
                ]
            })
            .collect();
        let _ = write!(
            out,
            "<p>{} observations were removed as gross errors (data snooping in the camera's \
             own self-calibration, before the joint adjustment):</p>",
            c.rejected.len()
        );
        out.push_str(&table(
            &[
                "image",
                "point id",
                "observed (px)",
                "residual (px)",
                "|residual| (px)",
                "test value",
            ],
            &rows,
            &[],
        ));
    }
    out
}
