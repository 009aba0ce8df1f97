//! Every export written and read back (the same camera to 1e-12), its structure as the other
//! tool expects it, the refusals, and the real files other tools wrote.

use std::path::{Path, PathBuf};

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_export::*;
use collinear_io::{
    CalibratedImage, CalibrationResult, CameraRecord, CorrelationMatrix, PoseRecord,
};

fn size() -> ImageSize {
    ImageSize {
        width: 1280,
        height: 960,
    }
}

fn camera(model: &str, params: &[f64]) -> Camera {
    Camera::new(
        LensModel::from_name(model).unwrap(),
        params.to_vec(),
        size(),
    )
    .unwrap()
}

fn opencv5() -> Camera {
    camera(
        "opencv5",
        &[
            901.25,
            899.5,
            641.3,
            478.7,
            -0.281325576,
            0.0291130406,
            0.0012123433,
            -0.000140825372,
            0.154865844,
        ],
    )
}

fn brown() -> Camera {
    camera(
        "brown-k3-p-b",
        &[
            900.0, 641.2, 478.9, -0.21, 0.07, -0.01, 1.3e-4, -2.1e-4, 3.0e-4, 0.0,
        ],
    )
}

fn fisheye() -> Camera {
    camera(
        "kannala-brandt",
        &[420.5, 421.0, 640.1, 479.2, 0.012, 0.0026, -0.0058, 0.0012],
    )
}

fn result_of(camera: &Camera) -> CalibrationResult {
    let sigmas = camera
        .model
        .param_names()
        .iter()
        .enumerate()
        .map(|(i, n)| {
            (
                n.to_string(),
                serde_json::Value::from(1e-3 * (i + 1) as f64),
            )
        })
        .collect();
    let images = (0..3)
        .map(|i| CalibratedImage {
            name: format!("img_{i:03}.png"),
            cam_from_world: (i != 1).then_some(PoseRecord {
                angle_axis: [0.1 * i as f64, -0.2, 0.05],
                translation: [-100.0, 50.0 + i as f64, 800.0],
            }),
            num_points: 54,
            rms_px: 0.2 + 0.01 * i as f64,
            residuals: Vec::new(),
        })
        .collect();
    CalibrationResult {
        verdict: None,
        units: "mm".into(),
        camera: CameraRecord::from(camera),
        sigmas,
        sigma0: 0.98,
        redundancy: 300,
        rms_px: 0.1963,
        images,
        mode: "psc".into(),
        ..Default::default()
    }
}

fn assert_same(a: &Camera, b: &Camera) {
    assert_eq!(a.model, b.model);
    assert_eq!(a.image_size, b.image_size);
    for (x, y) in a.params.iter().zip(&b.params) {
        assert!(
            (x - y).abs() <= 1e-12 * x.abs().max(1.0),
            "{:?} vs {:?}",
            a.params,
            b.params
        );
    }
}

#[test]
fn opencv_yaml_round_trips_every_opencv_family_model() {
    let opencv4 = camera(
        "opencv4",
        &[900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4],
    );
    let opencv8 = camera(
        "opencv8",
        &[
            900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4, 0.01, 0.1, -0.02, 0.03,
        ],
    );
    let opencv14 = camera(
        "opencv14",
        &[
            900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4, 0.01, 0.1, -0.02, 0.03, 1e-3,
            2e-3, -1e-3, 4e-4, 0.01, -0.02,
        ],
    );
    for cam in [opencv4, opencv5(), opencv8, opencv14, fisheye()] {
        let text = opencv_yaml(&result_of(&cam)).unwrap();
        let yaml = parse_opencv_yaml(&text).unwrap();
        assert_same(&yaml.camera(None).unwrap(), &cam);
        assert_eq!(yaml.avg_reprojection_error, Some(0.1963));
        // The view without a pose is left out; names say which views the rows are.
        assert_eq!(yaml.image_names, ["img_000.png", "img_002.png"]);
        assert_eq!(yaml.extrinsics[1], [0.2, -0.2, 0.05, -100.0, 52.0, 800.0]);
        assert_eq!(yaml.per_view_reprojection_errors, vec![0.2, 0.22]);
        assert_eq!(yaml.fisheye, cam.model == LensModel::KB4);
    }
}

#[test]
fn brown_goes_to_opencv_exactly_and_a_shear_is_refused() {
    let text = opencv_yaml(&result_of(&brown())).unwrap();
    let back = parse_opencv_yaml(&text).unwrap().camera(None).unwrap();
    let expected = collinear_camera::convert::brown_to_opencv(&brown()).unwrap();
    assert_same(&back, &expected);
    let mut sheared = brown();
    sheared.params[9] = 1e-4;
    let err = opencv_yaml(&result_of(&sheared)).unwrap_err().to_string();
    assert!(err.contains("B2") && err.contains("OpenCV"), "{err}");
}

/// The layout OpenCV's calibration sample writes, key by key.
#[test]
fn opencv_yaml_has_the_calibration_sample_structure() {
    let text = opencv_yaml(&result_of(&opencv5())).unwrap();
    assert!(text.starts_with("%YAML:1.0\n---\n"));
    for key in [
        "\nimage_width: 1280\n",
        "\nimage_height: 960\n",
        "\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [",
        "\ndistortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n",
        "\navg_reprojection_error: 0.1963\n",
        "\nper_view_reprojection_errors: !!opencv-matrix\n   rows: 2\n   cols: 1\n",
        "\nextrinsic_parameters: !!opencv-matrix\n   rows: 2\n   cols: 6\n",
        "\nfisheye_model: 0\n",
    ] {
        assert!(text.contains(key), "missing {key:?} in\n{text}");
    }
    assert!(text.lines().all(|l| l.len() <= 80), "{text}");
}

#[test]
fn colmap_line_shifts_the_principal_point_by_half_a_pixel_and_round_trips() {
    let line = colmap_camera_line(&opencv5(), 1).unwrap();
    let fields: Vec<&str> = line.split(' ').collect();
    assert_eq!(&fields[..4], ["1", "FULL_OPENCV", "1280", "960"]);
    assert_eq!(fields.len(), 4 + 12);
    assert_eq!(fields[6].parse::<f64>().unwrap(), 641.3 + 0.5);
    assert_eq!(fields[7].parse::<f64>().unwrap(), 478.7 + 0.5);
    let (id, back) = parse_colmap_camera_line(&line).unwrap();
    assert_eq!(id, 1);
    // FULL_OPENCV is opencv8 with k4..k6 zero: the same projection.
    assert_eq!(back.model.name(), "opencv8");
    for (x, y) in back.params.iter().zip(&opencv5().params) {
        assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0));
    }
    assert!(back.params[9..].iter().all(|v| *v == 0.0));
    let opencv4 = camera(
        "opencv4",
        &[900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4],
    );
    for (cam, model) in [
        (opencv4, "OPENCV"),
        (fisheye(), "OPENCV_FISHEYE"),
        (camera("pinhole", &[900.0, 901.0, 640.0, 480.0]), "PINHOLE"),
        (
            camera("pinhole-square", &[900.0, 640.0, 480.0]),
            "SIMPLE_PINHOLE",
        ),
    ] {
        let line = colmap_camera_line(&cam, 3).unwrap();
        assert!(line.starts_with(&format!("3 {model} 1280 960 ")), "{line}");
        assert_same(&parse_colmap_camera_line(&line).unwrap().1, &cam);
    }
    let txt = colmap_cameras_txt(&result_of(&opencv5())).unwrap();
    assert!(txt.starts_with("# Camera list") && txt.ends_with(&format!("{line}\n")));
    let mut prism = camera(
        "opencv12",
        &[
            900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4, 0.01, 0.1, -0.02, 0.03, 1e-3, 0.0,
            0.0, 0.0,
        ],
    );
    let err = colmap_camera_line(&prism, 1).unwrap_err().to_string();
    assert!(err.contains("s1") && err.contains("COLMAP"), "{err}");
    prism.params[12] = 0.0;
    assert!(colmap_camera_line(&prism, 1)
        .unwrap()
        .contains("FULL_OPENCV"));
}

#[test]
fn mrcal_cameramodel_round_trips_and_refuses_fisheye() {
    let opencv8 = camera(
        "opencv8",
        &[
            900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4, 0.01, 0.1, -0.02, 0.03,
        ],
    );
    for (cam, lensmodel) in [
        (opencv5(), "LENSMODEL_OPENCV5"),
        (opencv8, "LENSMODEL_OPENCV8"),
        (
            camera("pinhole", &[900.0, 901.0, 640.0, 480.0]),
            "LENSMODEL_PINHOLE",
        ),
    ] {
        let text = mrcal_cameramodel(&cam).unwrap();
        assert!(
            text.contains(&format!("'lensmodel':  '{lensmodel}'")),
            "{text}"
        );
        assert!(text.contains("'extrinsics': [ 0.0, 0.0, 0.0, 0.0, 0.0, 0.0 ]"));
        assert!(text.contains("'imagersize': [ 1280, 960 ]"));
        assert_same(&parse_mrcal_cameramodel(&text).unwrap(), &cam);
    }
    let back = parse_mrcal_cameramodel(&mrcal_cameramodel(&brown()).unwrap()).unwrap();
    assert_same(
        &back,
        &collinear_camera::convert::brown_to_opencv(&brown()).unwrap(),
    );
    let err = mrcal_cameramodel(&fisheye()).unwrap_err().to_string();
    assert!(
        err.contains("mrcal") && err.contains("Kannala-Brandt"),
        "{err}"
    );
    let err = parse_mrcal_cameramodel("{ 'lensmodel': 'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100', 'intrinsics': [1], 'imagersize': [10, 10] }")
        .unwrap_err()
        .to_string();
    assert!(err.contains("SPLINED"), "{err}");
}

#[test]
fn kalibr_camchain_radtan_and_equidistant() {
    let opencv4 = camera(
        "opencv4",
        &[900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4],
    );
    let text = kalibr_camchain(&result_of(&opencv4)).unwrap();
    for line in [
        "cam0:\n",
        "  camera_model: pinhole\n",
        "  intrinsics: [ 900.0, 901.0, 640.0, 480.0 ]\n",
        "  distortion_model: radtan\n",
        "  distortion_coeffs: [ -0.2, 0.05, 0.0001, -0.0003 ]\n",
        "  resolution: [1280, 960]\n",
    ] {
        assert!(text.contains(line), "missing {line:?} in\n{text}");
    }
    let text = kalibr_camchain(&result_of(&fisheye())).unwrap();
    assert!(text.contains("distortion_model: equidistant") && text.contains("0.0026"));
    let err = kalibr_camchain(&result_of(&opencv5()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("k3") && err.contains("radtan"), "{err}");
}

/// The summary's numbers against collinear-camera's millimetre view, and its sigmas against a
/// hand propagation: c = s * c_px exactly, so sigma(c) = s * sigma(c_px); K1 = K1_px / c^2 with
/// c and K1 correlated.
#[test]
fn photogrammetric_summary_values_and_sigmas() {
    let pitch = 0.0045;
    let mut result = result_of(&brown());
    let names: Vec<String> = brown()
        .model
        .param_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let n = names.len();
    let mut values = vec![0.0; n * n];
    for i in 0..n {
        values[i * n + i] = 1.0;
    }
    // rho(c, K1) = 0.5.
    values[3] = 0.5;
    values[3 * n] = 0.5;
    result.correlations = Some(CorrelationMatrix { names, values });
    let text = photogrammetric_summary(&result, Some(pitch)).unwrap();
    let row = |name: &str| -> (f64, f64) {
        let line = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no {name} in\n{text}"));
        let f: Vec<&str> = line.split_whitespace().collect();
        (f[2].parse().unwrap(), f[3].parse().unwrap())
    };
    let pp = collinear_camera::photogrammetric::to_photogrammetric(&brown(), pitch).unwrap();
    let (c, sigma_c) = row("c");
    assert!((c - pp.c_mm).abs() < 1e-12 * c);
    assert!((sigma_c - pitch * 1e-3).abs() < 1e-4 * sigma_c, "{sigma_c}");
    let (k1, sigma_k1) = row("K1");
    assert!((k1 - pp.k_mm[0]).abs() < 1e-10 * k1.abs());
    // K1_mm = K1 / (s c)^2: dK1_mm/dK1 = 1/(s c)^2, dK1_mm/dc = -2 K1 / (s^2 c^3).
    let (s_c, s_k) = (1e-3, 4e-3);
    let (ck, kk) = (900.0f64, -0.21f64);
    let (a, b) = (
        1.0 / (pitch * ck).powi(2),
        -2.0 * kk / (pitch * pitch * ck.powi(3)),
    );
    let expected = (a * a * s_k * s_k + b * b * s_c * s_c + 2.0 * a * b * 0.5 * s_c * s_k).sqrt();
    assert!(
        (sigma_k1 - expected).abs() < 1e-4 * expected,
        "{sigma_k1} vs {expected}"
    );
    assert!(text.contains("pixel pitch 0.0045 mm") && text.contains("full correlation matrix"));
    for name in ["x0", "y0", "K2", "K3", "P1", "P2", "B1", "B2"] {
        row(name);
    }
    // An OpenCV camera goes through its exact Brown form; a fisheye is refused.
    assert!(photogrammetric_summary(&result_of(&opencv5()), None)
        .unwrap()
        .contains("lengths in pixels"));
    assert!(photogrammetric_summary(&result_of(&fisheye()), Some(pitch)).is_err());
    // Groups the model does not have are not listed as zeros with zero sigma.
    let k2p = camera(
        "brown-k2-p",
        &[900.0, 641.2, 478.9, -0.21, 0.07, 1e-4, -2e-4],
    );
    let text = photogrammetric_summary(&result_of(&k2p), Some(pitch)).unwrap();
    assert!(text.contains("(no affinity B1 B2 in this model)"), "{text}");
    assert!(
        !text.lines().any(|l| l.starts_with("B1")) && text.lines().any(|l| l.starts_with("P2"))
    );
}

fn shared(relative: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} is absent", path.display());
        None
    }
}

/// Files OpenCV and mrcal wrote: OpenCV's sample calibration (with per-view extrinsics), the
/// ArUco sample's plain matrices without an image size, and mrcal's test model.
#[test]
// The literals are the files' text, digit for digit.
#[allow(clippy::excessive_precision)]
fn reads_files_written_by_opencv_and_mrcal() {
    if let Some(path) = shared("opencv_chessboard_stereo/left_intrinsics.yml") {
        let yaml = parse_opencv_yaml(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let cam = yaml.camera(None).unwrap();
        assert_eq!(cam.model.name(), "opencv5");
        assert_eq!(cam.params[0], 5.3591573396163199e+02);
        assert_eq!(cam.params[8], 2.3839153080878486e-01);
        assert_eq!(
            cam.image_size,
            ImageSize {
                width: 640,
                height: 480
            }
        );
        assert_eq!(yaml.extrinsics.len(), 13);
        assert_eq!(yaml.extrinsics[12][5], 3.1243767202759759e-01);
        assert_eq!(yaml.per_view_reprojection_errors.len(), 13);
        assert_eq!(yaml.avg_reprojection_error, Some(3.9259098975581364e-01));
    }
    if let Some(path) =
        shared("opencv_contrib_charuco_omni/modules/aruco/samples/tutorial_camera_params.yml")
    {
        let yaml = parse_opencv_yaml(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert!(yaml
            .camera(None)
            .unwrap_err()
            .to_string()
            .contains("image size"));
        let cam = read_camera_file(
            &path,
            Some(ImageSize {
                width: 640,
                height: 480,
            }),
        )
        .unwrap();
        assert_eq!(cam.params[..4], [628.158, 628.156, 324.099, 260.908]);
    }
    if let Some(path) = shared("mrcal/test/data/cam0.opencv8.cameramodel") {
        let cam = read_camera_file(&path, None).unwrap();
        assert_eq!(cam.model.name(), "opencv8");
        assert_eq!(cam.params[0], 1761.181055);
        assert_eq!(cam.params[11], 0.0500223357);
        assert_eq!(
            cam.image_size,
            ImageSize {
                width: 4000,
                height: 2200
            }
        );
    }
}

#[test]
fn read_camera_file_knows_each_format_by_its_content() {
    let dir = std::env::temp_dir().join(format!("collinear-export-read-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let result = result_of(&opencv5());
    let files = [
        ("r.json", collinear_io::to_json_string(&result)),
        ("c.yml", opencv_yaml(&result).unwrap()),
        ("c.cameramodel", mrcal_cameramodel(&opencv5()).unwrap()),
    ];
    for (name, text) in files {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        assert_same(&read_camera_file(&path, None).unwrap(), &opencv5());
    }
    std::fs::write(dir.join("bad.yml"), "%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 2. ]\n").unwrap();
    let err = read_camera_file(&dir.join("bad.yml"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.yml") && err.contains("3 x 3 matrix with 3 values"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
