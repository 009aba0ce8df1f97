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
    let path = dir.join("basalt.json");
    std::fs::write(&path, basalt_calibration(&double_sphere()).unwrap()).unwrap();
    assert_same(&read_camera_file(&path, None).unwrap(), &double_sphere());
    let path = dir.join("omni.yml");
    std::fs::write(&path, opencv_yaml(&result_of(&mei())).unwrap()).unwrap();
    assert_same(&read_camera_file(&path, None).unwrap(), &mei());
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
    let xml = dir.join("camera.xml");
    std::fs::write(
        &xml,
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n</opencv_storage>\n",
    )
    .unwrap();
    let err = read_camera_file(&xml, None).unwrap_err().to_string();
    assert!(
        err.contains("camera.xml") && err.contains("OpenCV XML") && err.contains(".yml"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn mei() -> Camera {
    camera(
        "mei",
        &[
            1105.5, 1104.25, 641.3, 478.9, 1.35, -0.18, 0.042, 2.5e-4, -1.5e-4,
        ],
    )
}

fn double_sphere() -> Camera {
    camera(
        "double-sphere",
        &[352.5, 351.75, 640.7, 480.2, -0.21, 0.585],
    )
}

fn eucm() -> Camera {
    camera("eucm", &[455.25, 454.5, 639.6, 479.3, 0.625, 1.07])
}

/// Rays over the whole sphere (up to 175 degrees off the axis): every ray `a` projects is
/// projected by `b` too, to within 1e-9 px, and the other way round; returns how many rays
/// both projected.
fn assert_same_projection(a: &Camera, b: &Camera) -> usize {
    let mut both = 0;
    for i in 0..36 {
        let theta = (175.0_f64 * i as f64 / 35.0).to_radians();
        for j in 0..24 {
            let phi = std::f64::consts::TAU * j as f64 / 24.0;
            let ray = nalgebra::Vector3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            match (a.project(&ray), b.project(&ray)) {
                (Ok(pa), Ok(pb)) => {
                    assert!(
                        (pa - pb).norm() <= 1e-9,
                        "{} vs {}: {pa} vs {pb} at theta {theta}",
                        a.model,
                        b.model
                    );
                    both += 1;
                }
                (Err(_), Err(_)) => {}
                (pa, pb) => panic!("{} vs {}: {pa:?} vs {pb:?}", a.model, b.model),
            }
        }
    }
    assert!(both > 100, "only {both} rays projected");
    both
}

/// The numbers of a `key: [ a, b ]` line of a camchain block (empty for `[]`).
fn kalibr_list(text: &str, key: &str) -> Vec<f64> {
    let line = text
        .lines()
        .find_map(|l| l.trim().strip_prefix(&format!("{key}: ")))
        .unwrap_or_else(|| panic!("no {key} in\n{text}"));
    line.trim_matches(|c| c == '[' || c == ']' || c == ' ')
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect()
}

fn kalibr_value<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find_map(|l| l.trim().strip_prefix(&format!("{key}: ")))
        .unwrap_or_else(|| panic!("no {key} in\n{text}"))
}

/// A camchain's cam0 read back as Kalibr reads it, into collinear's parameter order.
fn camera_from_camchain(text: &str) -> Camera {
    let i = kalibr_list(text, "intrinsics");
    let d = kalibr_list(text, "distortion_coeffs");
    let (model, params) = match (
        kalibr_value(text, "camera_model"),
        kalibr_value(text, "distortion_model"),
    ) {
        ("pinhole", "radtan") => ("opencv4", [&i[..], &d[..]].concat()),
        ("pinhole", "equidistant") => ("kannala-brandt", [&i[..], &d[..]].concat()),
        // Kalibr's omni: [xi, fu, fv, pu, pv]; radtan k1 k2 p1 p2.
        ("omni", "radtan") => ("mei", [&i[1..5], &i[..1], &d[..]].concat()),
        // [xi, alpha, fu, fv, pu, pv] and [alpha, beta, fu, fv, pu, pv]
        ("ds", "none") => ("double-sphere", [&i[2..6], &i[..2]].concat()),
        ("eucm", "none") => ("eucm", [&i[2..6], &i[..2]].concat()),
        other => panic!("unexpected {other:?}"),
    };
    let size = kalibr_list(
        &text
            .replace("resolution: [", "resolution: [ ")
            .replace(']', " ]"),
        "resolution",
    );
    assert_eq!(size, [1280.0, 960.0]);
    camera(model, &params)
}

/// cv::omnidir's layout for Mei (camera_matrix, a 1 x 4 distortion_coefficients, xi),
/// cv::fisheye's for KB4; both read back to the same camera.
#[test]
fn opencv_yaml_writes_mei_as_omnidir_and_kb4_as_fisheye() {
    let text = opencv_yaml(&result_of(&mei())).unwrap();
    for key in [
        "\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1105.5, 0.0, 641.3, 0.0, 1104.25, 478.9,",
        "\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n   data: [ -0.18, 0.042, 0.00025, -0.00015 ]\n",
        "\nxi: 1.35\n",
    ] {
        assert!(text.contains(key), "missing {key:?} in\n{text}");
    }
    assert!(!text.contains("fisheye_model"), "{text}");
    let yaml = parse_opencv_yaml(&text).unwrap();
    assert_eq!(yaml.xi, Some(1.35));
    let back = yaml.camera(None).unwrap();
    assert_same(&back, &mei());
    assert_same_projection(&back, &mei());

    let text = opencv_yaml(&result_of(&fisheye())).unwrap();
    for key in [
        "\nfisheye_model: 1\n",
        "\ndistortion_coefficients: !!opencv-matrix\n   rows: 4\n   cols: 1\n   dt: d\n   data: [ 0.012, 0.0026, -0.0058, 0.0012 ]\n",
    ] {
        assert!(text.contains(key), "missing {key:?} in\n{text}");
    }
    let back = parse_opencv_yaml(&text).unwrap().camera(None).unwrap();
    assert_same_projection(&back, &fisheye());
    // A broken omnidir file is an error that says what it needs.
    let broken = text.replace("fisheye_model: 1\n", "fisheye_model: 1\nxi: 0.5\n");
    let err = parse_opencv_yaml(&broken)
        .unwrap()
        .camera(None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("omnidir"), "{err}");
    // Double Sphere and EUCM have no OpenCV form.
    for cam in [double_sphere(), eucm()] {
        let err = opencv_yaml(&result_of(&cam)).unwrap_err().to_string();
        assert!(err.contains("OpenCV"), "{err}");
    }
}

/// Each wide-angle model as its Kalibr camera: the camchain read back in Kalibr's parameter
/// order projects as the camera does.
#[test]
fn kalibr_camchain_of_the_wide_angle_models() {
    for (cam, camera_model, distortion_model) in [
        (fisheye(), "pinhole", "equidistant"),
        (mei(), "omni", "radtan"),
        (double_sphere(), "ds", "none"),
        (eucm(), "eucm", "none"),
    ] {
        let text = kalibr_camchain(&result_of(&cam)).unwrap();
        assert_eq!(kalibr_value(&text, "camera_model"), camera_model, "{text}");
        assert_eq!(
            kalibr_value(&text, "distortion_model"),
            distortion_model,
            "{text}"
        );
        if distortion_model == "none" {
            assert!(text.contains("  distortion_coeffs: []\n"), "{text}");
        }
        let back = camera_from_camchain(&text);
        assert_same(&back, &cam);
        assert_same_projection(&back, &cam);
    }
    let text = kalibr_camchain(&result_of(&mei())).unwrap();
    assert!(
        text.contains("  intrinsics: [ 1.35, 1105.5, 1104.25, 641.3, 478.9 ]\n"),
        "{text}"
    );
    let text = kalibr_camchain(&result_of(&double_sphere())).unwrap();
    assert!(
        text.contains("  intrinsics: [ -0.21, 0.585, 352.5, 351.75, 640.7, 480.2 ]\n"),
        "{text}"
    );
    let kb6 = camera(
        "kb-k6",
        &[
            420.5, 421.0, 640.1, 479.2, 0.012, 0.0026, -0.0058, 0.0012, 1e-4, 0.0,
        ],
    );
    let err = kalibr_camchain(&result_of(&kb6)).unwrap_err().to_string();
    assert!(err.contains("Kalibr") && err.contains("k1..k4"), "{err}");
}

/// Basalt's layout, and each model read back from it projecting as the camera does; a Mei
/// camera without distortion is the equal EUCM (beta 1), a distortion-free OpenCV camera the
/// pinhole.
#[test]
fn basalt_calibration_round_trips_each_model() {
    let opencv0 = camera("opencv4", &[900.0, 901.0, 640.0, 480.0, 0.0, 0.0, 0.0, 0.0]);
    let mut unified = mei();
    unified.params[5..].fill(0.0);
    for (cam, camera_type) in [
        (camera("pinhole", &[900.0, 901.0, 640.0, 480.0]), "pinhole"),
        (opencv0, "pinhole"),
        (fisheye(), "kb4"),
        (double_sphere(), "ds"),
        (eucm(), "eucm"),
        (unified, "eucm"),
    ] {
        let text = basalt_calibration(&cam).unwrap();
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        let v = &doc["value0"];
        assert_eq!(v["intrinsics"][0]["camera_type"], camera_type, "{text}");
        assert_eq!(v["resolution"], serde_json::json!([[1280, 960]]));
        assert_eq!(v["T_imu_cam"][0]["qw"], 1.0);
        assert_eq!(v["calib_gyro_bias"].as_array().unwrap().len(), 12);
        for key in [
            "calib_accel_bias",
            "imu_update_rate",
            "accel_noise_std",
            "gyro_noise_std",
            "accel_bias_std",
            "gyro_bias_std",
            "cam_time_offset_ns",
            "vignette",
        ] {
            assert!(v.get(key).is_some(), "no {key} in\n{text}");
        }
        let back = parse_basalt_calibration(&text).unwrap();
        assert_eq!(back.len(), 1);
        assert_same_projection(&back[0], &cam);
    }
    let text = basalt_calibration(&double_sphere()).unwrap();
    assert!(
        text.contains("\"intrinsics\": {\n          \"fx\": 352.5,\n          \"fy\": 351.75,\n          \"cx\": 640.7,\n          \"cy\": 480.2,\n          \"xi\": -0.21,\n          \"alpha\": 0.585\n        }"),
        "{text}"
    );
    for (cam, word) in [(opencv5(), "k1"), (mei(), "radial-tangential")] {
        let err = basalt_calibration(&cam).unwrap_err().to_string();
        assert!(err.contains("Basalt") && err.contains(word), "{err}");
    }
    let err = parse_basalt_calibration(
        r#"{"value0": {"intrinsics": [{"camera_type": "fov", "intrinsics": {"fx": 1}}], "resolution": [[10, 10]]}}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("fov"), "{err}");
}

/// What each format holds exactly: COLMAP and mrcal have no Double Sphere, EUCM or Mei, and
/// mrcal no Kannala-Brandt; the models to fit instead are ones the format holds.
#[test]
fn export_formats_say_what_they_hold() {
    let opencv4 = camera(
        "opencv4",
        &[900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, -3e-4],
    );
    let cams = [
        opencv4,
        opencv5(),
        fisheye(),
        mei(),
        double_sphere(),
        eucm(),
    ];
    let expected = [
        // opencv4 opencv5 KB4 Mei DS EUCM
        (
            ExportFormat::OpenCvYaml,
            [true, true, true, true, false, false],
        ),
        (
            ExportFormat::OpenCvStereo,
            [true, true, true, false, false, false],
        ),
        (
            ExportFormat::Colmap,
            [true, true, true, false, false, false],
        ),
        (
            ExportFormat::Mrcal,
            [true, true, false, false, false, false],
        ),
        (ExportFormat::Kalibr, [true, false, true, true, true, true]),
        (
            ExportFormat::Basalt,
            [false, false, true, false, true, true],
        ),
    ];
    for (format, holds) in expected {
        for (cam, held) in cams.iter().zip(holds) {
            let answer = format.holds(cam);
            assert_eq!(answer.is_ok(), held, "{format:?} {}: {answer:?}", cam.model);
            if let Err(e) = answer {
                assert!(
                    matches!(&e, ExportError::NotRepresentable { format: f, .. } if *f == format.name()),
                    "{format:?}: {e}"
                );
            }
            for model in format.fit_models(cam) {
                let mut stand_in = fisheye();
                stand_in.model = model;
                stand_in.params = vec![0.0; model.num_params()];
                let names = model.param_names();
                for (i, v) in [900.0, 901.0, 640.0, 480.0].into_iter().enumerate() {
                    stand_in.params[i] = v;
                }
                if let Some(i) = names.iter().position(|n| *n == "beta") {
                    stand_in.params[i] = 1.0;
                }
                assert!(
                    format.holds(&stand_in).is_ok(),
                    "{format:?} does not hold its own fit model {model}"
                );
            }
        }
    }
    for cam in [mei(), double_sphere(), eucm()] {
        let err = colmap_camera_line(&cam, 1).unwrap_err().to_string();
        assert!(err.contains("COLMAP"), "{err}");
        let err = mrcal_cameramodel(&cam).unwrap_err().to_string();
        assert!(
            err.contains("mrcal") && err.contains("Double Sphere"),
            "{err}"
        );
    }
}

// mrcal's LENSMODEL_SPLINED_STEREOGRAPHIC in `.cameramodel` files: written and read back bit
// for bit, names parsed strictly, and the splined models of mrcal's test data checked against
// the OPENCV8 models mrcal fitted them to.

/// A splined camera fitted to a fisheye (Kannala-Brandt, ~95 degrees in the corners).
fn splined_fisheye() -> Camera {
    let size = ImageSize {
        width: 1280,
        height: 960,
    };
    let kb4 = Camera::new(
        LensModel::KB4,
        vec![401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5],
        size,
    )
    .unwrap();
    let model = LensModel::from_name("splined-stereographic-o3-16x12-fov200").unwrap();
    collinear_camera::fit::fit_model(&kb4, model, &collinear_camera::fit::FitOptions::default())
        .unwrap()
        .camera
}

#[test]
fn splined_cameramodel_round_trips_bit_for_bit() {
    let cam = splined_fisheye();
    let text = mrcal_cameramodel(&cam).unwrap();
    assert!(
        text.contains(
            "'lensmodel':  'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=200'"
        ),
        "{text}"
    );
    let back = parse_mrcal_cameramodel(&text).unwrap();
    assert_eq!(back, cam);
    assert!(ExportFormat::Mrcal.holds(&cam).is_ok());
    // a quadratic grid too, and the name's strictness
    let mut quadratic = cam.clone();
    quadratic.model = LensModel::from_name("splined-stereographic-o2-16x12-fov200").unwrap();
    let text = mrcal_cameramodel(&quadratic).unwrap();
    assert!(text.contains("LENSMODEL_SPLINED_STEREOGRAPHIC_order=2_Nx=16_Ny=12_fov_x_deg=200"));
    assert_eq!(parse_mrcal_cameramodel(&text).unwrap(), quadratic);
    let with = |name: &str, n: usize| {
        format!(
            "{{ 'lensmodel': '{name}', 'intrinsics': [{}], 'imagersize': [1280, 960] }}",
            vec!["100"; n].join(",")
        )
    };
    for bad in [
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=4_Nx=16_Ny=12_fov_x_deg=200",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=3_Ny=12_fov_x_deg=200",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Ny=12_Nx=16_fov_x_deg=200",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=200.5",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=200_",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=016_Ny=12_fov_x_deg=200",
        "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12",
    ] {
        let err = parse_mrcal_cameramodel(&with(bad, 388))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("splined") || err.contains("SPLINED"),
            "{bad}: {err}"
        );
    }
}

/// The other formats hold no splined camera, name why, and list models to fit that they do
/// hold (the perspective ones first: whether a splined camera is a fisheye depends on its
/// parameters).
#[test]
fn other_formats_fit_a_splined_camera() {
    let cam = splined_fisheye();
    for format in [
        ExportFormat::OpenCvYaml,
        ExportFormat::OpenCvStereo,
        ExportFormat::Colmap,
        ExportFormat::Kalibr,
        ExportFormat::Basalt,
    ] {
        let err = format.holds(&cam).unwrap_err();
        assert!(
            matches!(&err, ExportError::NotRepresentable { format: f, .. } if *f == format.name()),
            "{format:?}: {err}"
        );
        let models = format.fit_models(&cam);
        assert!(!models.is_empty(), "{format:?}");
        let first_wide = models.iter().position(|m| m.can_project_behind_camera());
        let last_perspective = models.iter().rposition(|m| m.is_perspective());
        if let (Some(w), Some(p)) = (first_wide, last_perspective) {
            assert!(p < w, "{format:?}: {models:?}");
        }
    }
    let err = photogrammetric_summary(&result_of(&cam), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("splined"), "{err}");
}

/// The `'extrinsics'` (rt_fromref: Rodrigues vector then translation) of a `.cameramodel`.
fn extrinsics(text: &str) -> (nalgebra::Rotation3<f64>, nalgebra::Vector3<f64>) {
    let start = text.find("'extrinsics'").unwrap();
    let open = start + text[start..].find('[').unwrap();
    let close = open + text[open..].find(']').unwrap();
    let v: Vec<f64> = text[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty()) // Python's trailing comma
        .map(|s| s.parse().unwrap())
        .collect();
    (
        nalgebra::Rotation3::new(nalgebra::Vector3::new(v[0], v[1], v[2])),
        nalgebra::Vector3::new(v[3], v[4], v[5]),
    )
}

/// mrcal's test data holds two splined models that `mrcal-convert-lensmodel --sampled
/// --distance 5` fitted to the OPENCV8 models beside them (their headers say so), each with
/// its own extrinsics (the fit's implied transform). Each point seen by the OPENCV8 camera 5 m
/// away, moved into the splined camera's frame, must project to the same pixel: within the
/// fit's own misfit, which an independent evaluation of mrcal's definition measures at
/// rms 0.06 / 0.04 px, max 0.20 / 0.12 px over a 21 x 11 grid (asserted: rms 0.1, max 0.3 px;
/// any mistake in the knot layout, the spline basis or the parameter order is off by
/// hundreds of pixels, as is the OPENCV8 camera without the implied transform). The file
/// also round-trips bit for bit and unprojects consistently over the image.
#[test]
fn mrcal_splined_test_models_match_their_opencv8_sources() {
    for cam in ["cam0", "cam1"] {
        let (Some(splined_path), Some(opencv_path)) = (
            shared(&format!("mrcal/test/data/{cam}.splined.cameramodel")),
            shared(&format!("mrcal/test/data/{cam}.opencv8.cameramodel")),
        ) else {
            continue;
        };
        let splined_text = std::fs::read_to_string(&splined_path).unwrap();
        let opencv_text = std::fs::read_to_string(&opencv_path).unwrap();
        let splined = parse_mrcal_cameramodel(&splined_text).unwrap();
        let opencv8 = parse_mrcal_cameramodel(&opencv_text).unwrap();
        assert_eq!(
            splined.model.name(),
            "splined-stereographic-o3-16x11-fov120"
        );
        assert_eq!(splined.params.len(), 4 + 2 * 16 * 11);
        let (r_s, t_s) = extrinsics(&splined_text);
        let (r_o, t_o) = extrinsics(&opencv_text);
        let (w, h) = (
            f64::from(opencv8.image_size.width),
            f64::from(opencv8.image_size.height),
        );
        let (mut sum_sq, mut max, mut n): (f64, f64, usize) = (0.0, 0.0, 0);
        for row in 0..11 {
            for col in 0..21 {
                let px = nalgebra::Vector2::new(
                    (w - 1.0) * f64::from(col) / 20.0,
                    (h - 1.0) * f64::from(row) / 10.0,
                );
                let p_in_opencv = opencv8.unproject(&px).unwrap() * 5.0;
                let p_in_ref = r_o.inverse() * (p_in_opencv - t_o);
                let p_in_splined = r_s * p_in_ref + t_s;
                let d = (splined.project(&p_in_splined).unwrap() - px).norm();
                sum_sq += d * d;
                max = max.max(d);
                n += 1;
            }
        }
        let rms = (sum_sq / n as f64).sqrt();
        println!("{cam}: splined vs opencv8 rms {rms:.3} px, max {max:.3} px");
        assert!(rms < 0.1 && max < 0.3, "{cam}: rms {rms}, max {max}");
        // written back and read again: the same camera, bit for bit
        let again = parse_mrcal_cameramodel(&mrcal_cameramodel(&splined).unwrap()).unwrap();
        assert_eq!(again, splined);
        // unprojection over the image is the inverse of projection
        for row in 0..=10 {
            for col in 0..=20 {
                let px = nalgebra::Vector2::new(
                    (w - 1.0) * f64::from(col) / 20.0,
                    (h - 1.0) * f64::from(row) / 10.0,
                );
                let ray = splined.unproject(&px).unwrap();
                assert!((splined.project(&ray).unwrap() - px).norm() < 1e-9);
            }
        }
    }
}
