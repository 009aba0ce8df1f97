//! Dot-field detection on rendered stepped fields (paper 003's layout: 2.5 mm lattice, three
//! levels 0.5 mm apart, 0.8 mm light dots, square/triangle/cross markers) with known truth.
//!
//! Tolerances. The renders use 2 x 2 samples per pixel (to keep the tests fast), which
//! quantises each edge pixel's coverage to quarters: the rendered edge is off by up to 1/8 px,
//! with signs varying round the ~35 edge pixels of a dot of 11 px diameter, so the centre error
//! from the rendering alone is about 0.125 / sqrt(35) * 1.5 = 0.03 px RMS (measured: 0.029 px
//! clean; 0.005 px with 8 x 8 samples and a 1 px blur). Grey-level noise of 3 on a contrast of
//! 180 adds about 0.01 px. RMS bounds are twice the expected 0.03..0.045 px, maxima 4 sigma.
//! A reported centre farther than 1 px from its dot's truth is a wrong id (neighbours are 34 px
//! apart), and the tests fail on any.

mod common;

use collinear_camera::Camera;
use collinear_detect::{
    detect_dot_field, detect_target, CentreMethod, DetectError, DotFieldDetection, DotFieldOptions,
};
use collinear_geom::transform::Rigid3;
use collinear_io::{from_json_str, to_json_string, TargetField, TargetGeometry};
use collinear_sim::{
    dot_field_target, render_dot_field, DotFieldImage, DotFieldRenderOptions, DotFieldSpec, RayMap,
    RenderOptions,
};
use common::{distorted, pinhole};
use nalgebra::{Matrix3, Rotation3, Vector3};

const W: u32 = 720;
const H: u32 = 540;
const F: f64 = 1500.0;

/// Camera above field point (x, y) at height `z` mm, looking down field -z, tilted by `tilt_x`
/// and `tilt_y` radians about its own x and y axes (and rolled by 0.03 rad).
fn pose(x: f64, y: f64, z: f64, tilt_x: f64, tilt_y: f64) -> Rigid3 {
    let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let tilt = Rotation3::from_euler_angles(tilt_x, tilt_y, 0.03).into_inner();
    let rotation = tilt * down;
    Rigid3 {
        rotation,
        translation: -(rotation * Vector3::new(x, y, z)),
    }
}

fn render(
    camera: &Camera,
    cam_from_field: &Rigid3,
    options: &DotFieldRenderOptions,
) -> DotFieldImage {
    let rays = RayMap::new(camera);
    render_dot_field(
        &DotFieldSpec::default(),
        camera,
        &rays,
        cam_from_field,
        options,
    )
    .unwrap()
}

fn target() -> TargetField {
    dot_field_target(&DotFieldSpec::default(), "mm").unwrap()
}

/// Uneven light (40 % vignetting, 25 % gradient), 1 px blur, noise 3.
fn rough() -> DotFieldRenderOptions {
    let plain = DotFieldRenderOptions::default();
    DotFieldRenderOptions {
        render: RenderOptions {
            blur_sigma_px: 1.0,
            noise_sigma: 3.0,
            seed: 3,
            ..plain.render
        },
        vignetting: 0.4,
        gradient: 0.25,
        ..plain
    }
}

struct Score {
    found: usize,
    whole: usize,
    rms: f64,
    max: f64,
}

/// Compares a detection with the truth; panics on an id not in view or a centre more than 1 px
/// from its dot's (a wrong id).
fn score(found: &DotFieldDetection, truth: &DotFieldImage) -> Score {
    let (mut s2, mut max) = (0.0f64, 0.0f64);
    assert!(found.ids.windows(2).all(|w| w[0] < w[1]), "ids increase");
    for (id, p) in found.ids.iter().zip(&found.pixels) {
        let t = truth
            .dots
            .iter()
            .find(|d| d.id == *id)
            .unwrap_or_else(|| panic!("id {id} reported but not in view"));
        let e = (p - t.pixel).norm();
        assert!(
            e < 1.0,
            "id {id} at {p} but its dot is at {}: a wrong id",
            t.pixel
        );
        s2 += e * e;
        max = max.max(e);
    }
    Score {
        found: found.ids.len(),
        whole: truth.dots.iter().filter(|d| d.whole).count(),
        rms: (s2 / found.ids.len().max(1) as f64).sqrt(),
        max,
    }
}

fn check(name: &str, truth: &DotFieldImage, min_fraction: f64, rms: f64, max: f64) -> Score {
    let found = detect_dot_field(&truth.image, &target(), &DotFieldOptions::default())
        .unwrap()
        .unwrap_or_else(|| panic!("{name}: no field found"));
    let s = score(&found, truth);
    eprintln!(
        "{name}: {} of {} whole dots, rms {:.4} px, max {:.4} px, scale {}",
        s.found, s.whole, s.rms, s.max, found.scale
    );
    assert!(
        s.found as f64 >= min_fraction * s.whole as f64,
        "{name}: {} of {} dots",
        s.found,
        s.whole
    );
    assert!(
        s.rms < rms && s.max < max,
        "{name}: rms {} max {}",
        s.rms,
        s.max
    );
    s
}

/// Clean, then uneven light with blur and noise: all dots but those within a measuring window
/// (about 9 px) of the border are found (the field runs past the top and bottom edges, cutting
/// dots there, which must not be reported).
#[test]
fn clean_and_shaded_fields_are_found_with_correct_ids() {
    let camera = pinhole(W, H, F);
    let view = pose(0.3, -0.2, 110.0, 0.0, 0.0);
    let clean = render(&camera, &view, &DotFieldRenderOptions::default());
    check("clean", &clean, 0.97, 0.06, 0.15);
    let shaded = render(&camera, &view, &rough());
    check("shaded", &shaded, 0.97, 0.07, 0.18);
}

/// Dust specks, a scratch and a reflection: they must not become dots. The saturated
/// reflection hides about nine dots.
#[test]
fn artefacts_are_rejected() {
    let camera = pinhole(W, H, F);
    let options = DotFieldRenderOptions {
        dust_specks: 60,
        scratch: true,
        reflection: true,
        ..rough()
    };
    let truth = render(&camera, &pose(0.3, -0.2, 110.0, 0.0, 0.0), &options);
    check("artefacts", &truth, 0.93, 0.07, 0.18);
}

/// Strong barrel distortion (k1 = -0.2) and 7 and 5 degrees of tilt: the local growth follows
/// the curved rows and the height parallax of the levels.
#[test]
fn distorted_tilted_view() {
    let camera = distorted(W, H, F);
    let truth = render(&camera, &pose(1.0, 0.5, 110.0, 0.12, -0.08), &rough());
    check("distorted_tilt", &truth, 0.97, 0.09, 0.2);
}

/// Dots of 30 px and markers of 60 px exceed the full-resolution background window: the field
/// is found at a coarser scale and measured at full resolution (the grey centroid there is
/// pulled by the light gradient across the large dots, to 0.15 px; the ellipse fit is not).
#[test]
fn large_dots_are_found_at_a_coarser_scale() {
    let camera = pinhole(W, H, F);
    let truth = render(&camera, &pose(0.3, -0.2, 40.0, 0.0, 0.0), &rough());
    let found = detect_dot_field(&truth.image, &target(), &DotFieldOptions::default())
        .unwrap()
        .expect("field");
    assert!(found.scale >= 1, "scale {}", found.scale);
    let s = score(&found, &truth);
    assert!(
        s.found as f64 >= 0.9 * s.whole as f64,
        "{} of {}",
        s.found,
        s.whole
    );
    assert!(s.rms < 0.1 && s.max < 0.2, "rms {} max {}", s.rms, s.max);
    let centroid = detect_dot_field(
        &truth.image,
        &target(),
        &DotFieldOptions {
            centre_method: CentreMethod::GreyCentroid,
            ..DotFieldOptions::default()
        },
    )
    .unwrap()
    .expect("field");
    assert!(score(&centroid, &truth).rms < 0.3);
}

/// A mirror image (no front view shows it) and an image without a field give no ids; a field
/// read back from its JSON file is found through `detect_target`.
#[test]
fn no_field_and_mirror_images_give_none() {
    let camera = pinhole(W, H, F);
    let truth = render(&camera, &pose(0.3, -0.2, 110.0, 0.0, 0.0), &rough());
    let mirrored = image::imageops::flip_horizontal(&truth.image);
    assert!(
        detect_dot_field(&mirrored, &target(), &DotFieldOptions::default())
            .unwrap()
            .is_none()
    );
    let mut blank = image::GrayImage::from_pixel(W, H, image::Luma([40]));
    for (k, p) in blank.pixels_mut().enumerate() {
        p[0] = 40 + ((k * 7919) % 11) as u8;
    }
    assert!(
        detect_dot_field(&blank, &target(), &DotFieldOptions::default())
            .unwrap()
            .is_none()
    );
    let json = to_json_string(&target());
    let read: TargetField = from_json_str(&json, std::path::Path::new("field.json")).unwrap();
    let d = detect_target(&truth.image, &read).unwrap().expect("field");
    assert!(d.ids.len() > 250);
}

#[test]
fn bad_input_is_an_error() {
    let image = image::GrayImage::from_pixel(4, 4, image::Luma([0]));
    assert!(matches!(
        detect_dot_field(&image, &target(), &DotFieldOptions::default()),
        Err(DetectError::InvalidInput(_))
    ));
    let big = image::GrayImage::from_pixel(64, 64, image::Luma([0]));
    let board = TargetField {
        units: "mm".into(),
        geometry: TargetGeometry::Chessboard {
            cols: 4,
            rows: 3,
            square: 10.0,
        },
        points: Vec::new(),
        scale_bars: Vec::new(),
    };
    assert!(detect_dot_field(&big, &board, &DotFieldOptions::default()).is_err());
    let mut no_square = target();
    if let TargetGeometry::DotField { markers, .. } = &mut no_square.geometry {
        markers.retain(|m| m.shape != collinear_io::MarkerShape::Square);
    }
    assert!(detect_dot_field(&big, &no_square, &DotFieldOptions::default()).is_err());
    let options = DotFieldOptions {
        match_tolerance: 0.7,
        ..DotFieldOptions::default()
    };
    assert!(detect_dot_field(&big, &target(), &options).is_err());
}
