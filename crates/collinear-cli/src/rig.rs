//! `collinear calibrate --rig left,right ...`: cameras rigidly mounted together, calibrated
//! from synchronised views of one target (OpenCV's stereoCalibrate for two), with rig.json,
//! OpenCV's stereo.yml, Kalibr's camchain.yaml, summary.txt and report.html, all or nothing.
//!
//! Which image belongs to which camera and frame: an image belongs to the camera whose name
//! its file stem starts with (the longest such name, so `cam1` and `cam10` can coexist), and
//! its frame key is the rest of the stem without leading `_`, `-` or `.` (left01.jpg ->
//! camera "left", frame "01"). Images of different cameras with the same key were taken at the
//! same instant.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use collinear_calib::{calibrate_rig, RigCalibration, RigCameraStart, RigOptions};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_export::{
    kalibr_rig_camchain, opencv_stereo_yaml, read_camera_file, rig_summary, ExportError,
    StereoMatrices,
};
use collinear_geom::rotation::matrix_to_angle_axis;
use collinear_geom::transform::Rigid3;
use collinear_io::{
    to_json_string, CameraInfo, CameraRecord, ObservationSet, PoseRecord, RigCameraRecord,
    RigFrameRecord, RigImageRecord, RigPairRecord, RigRejectedRecord, RigResult, TargetField,
};
use collinear_rectify::stereo_rectify;
use nalgebra::{Matrix3, Matrix6, Vector3};

use crate::calibrate::{observation_inputs, Mode};
use crate::detect::{detect_images, load_target, DetectOptions};
use collinear_report::ReportOptions;

use crate::output_set::OutputSet;
use crate::outputs::{export_camera, print_written, write_outputs};
use crate::outputs::{OutputFile, Outputs};

/// The rectification alpha of stereo.yml (as `collinear rectify`'s default): only valid pixels.
const STEREO_ALPHA: f64 = 0.0;

/// What `collinear calibrate --rig` was asked to do.
pub struct RigRequest<'a> {
    /// `--rig`, e.g. "left,right".
    pub names: &'a str,
    pub images: &'a [PathBuf],
    pub observations: Option<&'a Path>,
    pub target_spec: &'a str,
    pub image_size: Option<ImageSize>,
    pub mode: Mode,
    pub model: Option<&'a str>,
    /// `--fix-intrinsics A,B`: one camera file per camera.
    pub fix_intrinsics: Option<&'a str>,
    pub sigma_px: Option<f64>,
    /// `--require-all`: every image must show the target.
    pub require_all: bool,
    /// `--max-memory-gb`, bytes.
    pub max_memory_bytes: u64,
    pub output: &'a Path,
    /// The output folder's set, begun (locked) before any work.
    pub set: OutputSet,
}

/// The camera names of `--rig`: at least two, distinct, none empty.
pub fn parse_camera_names(text: &str) -> anyhow::Result<Vec<String>> {
    let names: Vec<String> = text.split(',').map(|s| s.trim().to_string()).collect();
    if names.iter().any(String::is_empty) {
        bail!("--rig {text:?} has an empty camera name; give names such as --rig left,right");
    }
    if names.len() < 2 {
        bail!(
            "--rig {text:?} names one camera; a rig needs at least two (e.g. --rig left,right), and one camera is calibrated without --rig"
        );
    }
    let distinct: BTreeSet<&String> = names.iter().collect();
    if distinct.len() != names.len() {
        bail!("--rig {text:?} names a camera twice");
    }
    Ok(names)
}

/// The camera (index into `names`) and frame key of an image name by the prefix rule of the
/// module header; `None` when its stem starts with no camera name.
pub fn camera_and_frame(name: &str, names: &[String]) -> Option<(usize, String)> {
    let stem = Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned());
    let (camera, prefix) = names
        .iter()
        .enumerate()
        .filter(|(_, n)| stem.starts_with(n.as_str()))
        .max_by_key(|(_, n)| n.len())?;
    let key = stem[prefix.len()..].trim_start_matches(['_', '-', '.']);
    Some((camera, key.to_string()))
}

/// Camera and frame key of every name, by [`camera_and_frame`]. Errors name the images whose
/// stem starts with no camera name, and a frame key seen twice for one camera.
pub fn assign_images(
    image_names: &[String],
    names: &[String],
) -> anyhow::Result<Vec<(usize, String)>> {
    let assigned: Vec<Option<(usize, String)>> = image_names
        .iter()
        .map(|n| camera_and_frame(n, names))
        .collect();
    let unmatched: Vec<&str> = image_names
        .iter()
        .zip(&assigned)
        .filter(|(_, a)| a.is_none())
        .map(|(n, _)| n.as_str())
        .collect();
    if !unmatched.is_empty() {
        bail!(
            "{} image(s) belong to no camera of --rig {}: {}; an image belongs to the camera whose name its file name starts with (left01.jpg -> camera left, frame 01): rename them or leave them out",
            unmatched.len(),
            names.join(","),
            unmatched.join(", ")
        );
    }
    let assigned: Vec<(usize, String)> = assigned.into_iter().flatten().collect();
    check_unique_frames(image_names, &assigned, names)?;
    Ok(assigned)
}

fn check_unique_frames(
    image_names: &[String],
    assigned: &[(usize, String)],
    names: &[String],
) -> anyhow::Result<()> {
    let mut seen: BTreeMap<(usize, &str), &str> = BTreeMap::new();
    for (image, (camera, key)) in image_names.iter().zip(assigned) {
        if let Some(first) = seen.insert((*camera, key.as_str()), image.as_str()) {
            bail!(
                "{first} and {image} are both camera {} frame {key:?}: each camera has one image per frame; leave one out",
                names[*camera]
            );
        }
    }
    Ok(())
}

/// Observations of all cameras, in `names` order, with each image's frame key.
struct RigInputs {
    observations: ObservationSet,
    frame_keys: Vec<String>,
    target: TargetField,
}

/// Detects the target in each camera's images (one detection run per camera, each with its
/// own image size).
fn image_inputs(
    images: &[PathBuf],
    names: &[String],
    target_spec: &str,
    sigma_px: Option<f64>,
    require_all: bool,
) -> anyhow::Result<RigInputs> {
    let file_names: Vec<String> = images
        .iter()
        .map(|p| crate::paths::image_name(p))
        .collect::<anyhow::Result<_>>()?;
    let assigned = assign_images(&file_names, names)?;
    let per_camera: Vec<Vec<PathBuf>> = (0..names.len())
        .map(|c| {
            images
                .iter()
                .zip(&assigned)
                .filter(|(_, (camera, _))| *camera == c)
                .map(|(p, _)| p.clone())
                .collect()
        })
        .collect();
    if let Some(c) = per_camera.iter().position(Vec::is_empty) {
        let name = &names[c];
        bail!(
            "no image belongs to camera {name}: give its images (named {name}01.jpg, {name}02.jpg, ...)"
        );
    }
    let target = load_target(target_spec)?;
    let mut observations = ObservationSet {
        cameras: Vec::new(),
        images: Vec::new(),
    };
    let mut frame_keys = Vec::new();
    for (c, (name, paths)) in names.iter().zip(per_camera).enumerate() {
        eprintln!(
            "detecting {target_spec} in {} images of camera {name}...",
            paths.len()
        );
        let options = DetectOptions {
            sigma_px,
            progress: true,
            overlay_dir: None,
        };
        let run = detect_images(&paths, &target, &target.geometry, &options)
            .with_context(|| format!("camera {name}"))?;
        for (path, why) in &run.failures {
            eprintln!("  {}: {why}", path.display());
        }
        if require_all {
            crate::detect::require_all(&run.failures, paths.len())
                .with_context(|| format!("camera {name}"))?;
        }
        if run.observations.images.is_empty() {
            bail!(
                "camera {name}: the target {target_spec} was found in none of its {} images (first: {}); check the target's size and that the whole target is visible",
                paths.len(),
                paths[0].display()
            );
        }
        let size = run.observations.cameras[0].image_size;
        eprintln!(
            "  found in {} of {} images ({}x{} px)",
            run.observations.images.len(),
            paths.len(),
            size.width,
            size.height
        );
        observations.cameras.push(CameraInfo {
            name: name.clone(),
            image_size: size,
        });
        for mut image in run.observations.images {
            let (_, key) = camera_and_frame(&image.name, names)
                .context("a detected image lost its camera prefix")?;
            image.camera = c;
            observations.images.push(image);
            frame_keys.push(key);
        }
    }
    Ok(RigInputs {
        observations,
        frame_keys,
        target,
    })
}

/// An observation set with several cameras: its cameras reordered as `names`, frames from the
/// image names when every image name starts with its camera's name, otherwise from the order
/// (the k-th image of each camera is frame k).
fn observation_rig_inputs(
    path: &Path,
    names: &[String],
    target_spec: &str,
    image_size: Option<ImageSize>,
) -> anyhow::Result<RigInputs> {
    let inputs = observation_inputs(path, target_spec, image_size)?;
    let set = inputs.observations;
    let listed: Vec<&str> = set.cameras.iter().map(|c| c.name.as_str()).collect();
    let mut index_of = Vec::with_capacity(names.len());
    for name in names {
        let Some(i) = listed.iter().position(|n| n == name) else {
            bail!(
                "{}: camera {name} of --rig is not in the file (its cameras: {}); give --rig with the file's camera names",
                path.display(),
                listed.join(", ")
            );
        };
        index_of.push(i);
    }
    if let Some(extra) = listed.iter().find(|n| !names.iter().any(|m| m == *n)) {
        bail!(
            "{}: the file's camera {extra} is not in --rig {}; name every camera of the file",
            path.display(),
            names.join(",")
        );
    }
    let mut observations = ObservationSet {
        cameras: index_of.iter().map(|&i| set.cameras[i].clone()).collect(),
        images: Vec::new(),
    };
    for (c, &i) in index_of.iter().enumerate() {
        observations.images.extend(
            set.images
                .iter()
                .filter(|image| image.camera == i)
                .cloned()
                .map(|mut image| {
                    image.camera = c;
                    image
                }),
        );
    }
    let image_names: Vec<String> = observations.images.iter().map(|i| i.name.clone()).collect();
    let by_name: Option<Vec<String>> = observations
        .images
        .iter()
        .map(|image| {
            camera_and_frame(&image.name, names)
                .filter(|(c, _)| *c == image.camera)
                .map(|(_, key)| key)
        })
        .collect();
    let frame_keys = match by_name {
        Some(keys) => {
            println!("frames from the image names (camera name + frame key)");
            keys
        }
        None => {
            println!("frames from the image order: the image names do not all start with their camera's name, so the k-th image of each camera is frame k");
            let mut count = vec![0usize; names.len()];
            observations
                .images
                .iter()
                .map(|image| {
                    count[image.camera] += 1;
                    (count[image.camera] - 1).to_string()
                })
                .collect()
        }
    };
    let assigned: Vec<(usize, String)> = observations
        .images
        .iter()
        .zip(&frame_keys)
        .map(|(i, k)| (i.camera, k.clone()))
        .collect();
    check_unique_frames(&image_names, &assigned, names)
        .map_err(|e| e.context(path.display().to_string()))?;
    Ok(RigInputs {
        observations,
        frame_keys,
        target: inputs.target,
    })
}

/// `collinear calibrate --rig`.
pub fn run(request: RigRequest) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let names = parse_camera_names(request.names)?;
    if request.mode == Mode::Opencv {
        bail!("--rig takes --mode psc (the default) or --mode joint --model M, not --mode opencv");
    }
    let (cameras, fix_intrinsics, mode) = camera_starts(&request, names.len())?;
    let inputs = match (request.observations, request.images.is_empty()) {
        (Some(_), false) => bail!("give either images or --observations, not both"),
        (None, true) => bail!(
            "nothing to calibrate: give the images of every camera (collinear calibrate --rig left,right --target SPEC left*.jpg right*.jpg -o OUT) or --observations FILE"
        ),
        (Some(path), true) => {
            observation_rig_inputs(path, &names, request.target_spec, request.image_size)?
        }
        (None, false) => {
            image_inputs(
                request.images,
                &names,
                request.target_spec,
                request.sigma_px,
                request.require_all,
            )?
        }
    };
    // Frame numbers in the order of their keys.
    let keys: Vec<String> = inputs
        .frame_keys
        .iter()
        .cloned()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let frame_of_image: Vec<usize> = inputs
        .frame_keys
        .iter()
        .map(|k| keys.binary_search(k).unwrap_or_default())
        .collect();
    let mut options = RigOptions {
        cameras,
        fix_intrinsics,
        sigma_px: request.sigma_px,
        ..RigOptions::default()
    };
    options.lm.max_memory_bytes = request.max_memory_bytes;
    options.psc.lm.max_memory_bytes = request.max_memory_bytes;
    eprintln!(
        "calibrating the rig ({mode}): {} cameras, {} images, {} frames...",
        names.len(),
        inputs.observations.images.len(),
        keys.len()
    );
    let rig = calibrate_rig(
        &inputs.observations,
        &frame_of_image,
        &inputs.target,
        &options,
    )
    .context("calibrating the rig")?;
    let result = rig_result(&rig, &inputs, &keys, request.target_spec, &mode)?;
    let outputs = rig_outputs(&result)?;
    print!("{}", rig_summary(&result));
    write_outputs(request.set, &outputs.files)?;
    print_written(request.output, &outputs);
    eprintln!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

/// Per camera how it starts, whether intrinsics are held, and the mode's name.
fn camera_starts(
    request: &RigRequest,
    num_cameras: usize,
) -> anyhow::Result<(Vec<RigCameraStart>, bool, String)> {
    if let Some(files) = request.fix_intrinsics {
        let paths: Vec<&str> = files.split(',').map(str::trim).collect();
        if paths.len() != num_cameras {
            bail!(
                "--fix-intrinsics gives {} camera file(s) for {num_cameras} cameras; give one per camera of --rig, in its order",
                paths.len()
            );
        }
        let cameras = paths
            .iter()
            .map(|p| {
                read_camera_file(Path::new(p), request.image_size)
                    .map(RigCameraStart::Camera)
                    .with_context(|| format!("--fix-intrinsics {p}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        return Ok((cameras, true, "fixed-intrinsics".into()));
    }
    match request.mode {
        Mode::Joint => {
            let model = LensModel::from_name(request.model.unwrap_or("opencv5"))?;
            Ok((
                vec![RigCameraStart::Model(model); num_cameras],
                false,
                "joint".into(),
            ))
        }
        _ => {
            if request.model.is_some() {
                bail!("--model needs --mode joint (psc chooses each camera's model itself)");
            }
            Ok((vec![RigCameraStart::Psc; num_cameras], false, "psc".into()))
        }
    }
}

fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    let mut out = [0.0; 9];
    for (i, v) in out.iter_mut().enumerate() {
        *v = m[(i / 3, i % 3)];
    }
    out
}

/// Angle of the rotation of a pose with covariance `covariance` (angle-axis first), and its
/// standard deviation: the angle is |a|, so its gradient is a / |a|.
fn rotation_angle(pose: &Rigid3, covariance: &Matrix6<f64>) -> (f64, f64) {
    let a = matrix_to_angle_axis(&pose.rotation);
    let angle = a.norm();
    if angle == 0.0 {
        return (0.0, 0.0);
    }
    let u: Vector3<f64> = a / angle;
    let variance = (u.transpose() * covariance.fixed_view::<3, 3>(0, 0) * u)[(0, 0)];
    (angle, variance.max(0.0).sqrt())
}

/// The rig.json document of a calibration.
fn rig_result(
    rig: &RigCalibration,
    inputs: &RigInputs,
    keys: &[String],
    target_spec: &str,
    mode: &str,
) -> anyhow::Result<RigResult> {
    let observations = &inputs.observations;
    let cameras = rig
        .cameras
        .iter()
        .map(|c| RigCameraRecord {
            name: c.name.clone(),
            camera: CameraRecord::from(&c.camera),
            sigmas: c
                .camera
                .model
                .param_names()
                .iter()
                .zip(&c.param_sigmas)
                .map(|(n, s)| (n.to_string(), serde_json::Value::from(*s)))
                .collect(),
            cam_from_rig: PoseRecord::from(&c.cam_from_rig),
            cam_from_rig_sigmas: c.cam_from_rig_sigmas,
            cam_from_rig_covariance: c.cam_from_rig_covariance.transpose().as_slice().to_vec(),
            num_images: c.num_images,
            num_points: c.num_points,
            rms_px: c.rms_px,
            rejected: c
                .rejected
                .iter()
                .map(|r| RigRejectedRecord {
                    image: r.image.clone(),
                    id: r.id,
                    observed_px: observations
                        .images
                        .get(r.image_index)
                        .and_then(|i| i.points.iter().find(|p| p.id == r.id))
                        .map_or([0.0; 2], |p| [p.u, p.v]),
                    residual_px: r.residual_px,
                    test_value: r.test_value,
                })
                .collect(),
            model_choice: c.model_choice.clone().unwrap_or_default(),
        })
        .collect();
    let frames = rig
        .frames
        .iter()
        .map(|f| RigFrameRecord {
            key: keys.get(f.frame).cloned().unwrap_or_default(),
            rig_from_world: PoseRecord::from(&f.rig_from_world),
            images: f
                .images
                .iter()
                .filter_map(|&i| observations.images.get(i).map(|im| im.name.clone()))
                .collect(),
        })
        .collect();
    let images = observations
        .images
        .iter()
        .enumerate()
        .map(|(i, image)| {
            let stats = rig.per_image.get(i);
            RigImageRecord {
                name: image.name.clone(),
                camera: image.camera,
                frame: inputs.frame_keys[i].clone(),
                num_points: stats.map_or(0, |s| s.num_points),
                rms_px: stats.map_or(0.0, |s| s.rms_px),
            }
        })
        .collect();
    let mut pairs = Vec::new();
    for b in 1..rig.cameras.len() {
        let pose = rig.cam_b_from_cam_a(0, b)?;
        let covariance = rig.cam_b_from_cam_a_covariance(0, b)?;
        let (baseline, baseline_sigma) = rig.baseline(0, b)?;
        let (angle, angle_sigma) = rotation_angle(&pose, &covariance);
        pairs.push(RigPairRecord {
            cameras: [0, b],
            rotation: row_major(&pose.rotation),
            translation: [pose.translation.x, pose.translation.y, pose.translation.z],
            covariance: covariance.transpose().as_slice().to_vec(),
            baseline,
            baseline_sigma,
            rotation_deg: angle.to_degrees(),
            rotation_sigma_deg: angle_sigma.to_degrees(),
        });
    }
    Ok(RigResult {
        units: inputs.target.units.clone(),
        target: target_spec.to_string(),
        mode: mode.to_string(),
        cameras,
        frames,
        images,
        rms_px: rig.rms_px,
        sigma0: rig.sigma0,
        redundancy: rig.redundancy,
        pairs,
    })
}

/// `cam_b_from_cam_a` from the two cameras' `cam_from_rig` in a rig document.
pub fn relative_pose(rig: &RigResult, a: usize, b: usize) -> Rigid3 {
    let pose = |c: usize| Rigid3::from(&rig.cameras[c].cam_from_rig);
    pose(b).compose(&pose(a).inverse())
}

/// The cameras of a rig document.
pub fn rig_cameras(rig: &RigResult) -> anyhow::Result<Vec<Camera>> {
    rig.cameras
        .iter()
        .map(|c| {
            c.camera
                .to_camera()
                .map_err(|e| anyhow::anyhow!("camera {}: {e}", c.name))
        })
        .collect()
}

/// The rectification of cameras `left`, `right` as OpenCV's matrices.
pub fn stereo_matrices(
    left: &Camera,
    right: &Camera,
    right_from_left: &Rigid3,
    alpha: f64,
) -> anyhow::Result<(StereoMatrices, collinear_rectify::StereoRectification)> {
    let rect = stereo_rectify(left, right, right_from_left, alpha)?;
    // As stereoRectify, P2 carries the baseline component along the rectified axis only (the
    // others are zero up to rounding).
    let axis = usize::from(rect.vertical);
    let projection = |camera: &Camera, shift: Option<&Vector3<f64>>| {
        let (f, cx, cy) = (camera.params[0], camera.params[2], camera.params[3]);
        let mut t = Vector3::zeros();
        if let Some(shift) = shift {
            t[axis] = shift[axis] * f;
        }
        [
            f,
            0.0,
            cx,
            t.x,
            0.0,
            camera.params[1],
            cy,
            t.y,
            0.0,
            0.0,
            1.0,
            t.z,
        ]
    };
    let mut q = [0.0; 16];
    for (i, v) in q.iter_mut().enumerate() {
        *v = rect.disparity_to_depth[(i / 4, i % 4)];
    }
    let matrices = StereoMatrices {
        r1: row_major(&rect.left_rect_from_left),
        r2: row_major(&rect.right_rect_from_right),
        p1: projection(&rect.left_camera, None),
        p2: projection(
            &rect.right_camera,
            Some(&rect.right_rect_from_left_rect.translation),
        ),
        q,
        alpha,
    };
    Ok((matrices, rect))
}

/// rig.json, stereo.yml (two cameras), camchain.yaml, summary.txt and report.html, in memory.
fn rig_outputs(result: &RigResult) -> anyhow::Result<Outputs> {
    let mut outputs = Outputs {
        files: vec![OutputFile {
            name: "rig.json",
            bytes: to_json_string(result).into_bytes(),
        }],
        skipped: Vec::new(),
    };
    let cameras = rig_cameras(result)?;
    let mut exported = Vec::with_capacity(cameras.len());
    for (camera, record) in cameras.iter().zip(&result.cameras) {
        let (camera, warning) = export_camera(camera)?;
        if let Some(w) = warning {
            println!(
                "note: camera {}: {}\n    what to do: {}",
                record.name, w.message, w.remedy
            );
        }
        exported.push(camera);
    }
    if exported.len() == 2 {
        // Two cameras that look in very different directions are a rig but not a stereo pair:
        // rig.json still holds them, stereo.yml is left out with the reason.
        match stereo_matrices(
            &exported[0],
            &exported[1],
            &relative_pose(result, 0, 1),
            STEREO_ALPHA,
        ) {
            Ok((matrices, _)) => {
                let text = opencv_stereo_yaml(result, &exported[0], &exported[1], &matrices)
                    .context("making stereo.yml")?;
                outputs.files.push(OutputFile {
                    name: "stereo.yml",
                    bytes: text.into_bytes(),
                });
            }
            Err(e) => outputs
                .skipped
                .push(("stereo.yml", format!("the pair cannot be rectified: {e:#}"))),
        }
    } else {
        outputs.skipped.push((
            "stereo.yml",
            format!(
                "the rig has {} cameras; stereo.yml holds a pair (rig.json has every camera)",
                exported.len()
            ),
        ));
    }
    // Kalibr's T_cn_cnm1 is in metres; the rig's translations are in the target's units.
    match metres_per_unit(&result.units) {
        None => outputs.skipped.push((
            "camchain.yaml",
            format!(
                "Kalibr's transforms are in metres and the target's unit \"{}\" is not mm, cm or m",
                result.units
            ),
        )),
        Some(scale) => {
            let transforms: Vec<[f64; 16]> = (1..exported.len())
                .map(|n| {
                    let t = relative_pose(result, n - 1, n);
                    let r = row_major(&t.rotation);
                    [
                        r[0],
                        r[1],
                        r[2],
                        scale * t.translation.x,
                        r[3],
                        r[4],
                        r[5],
                        scale * t.translation.y,
                        r[6],
                        r[7],
                        r[8],
                        scale * t.translation.z,
                        0.0,
                        0.0,
                        0.0,
                        1.0,
                    ]
                })
                .collect();
            match kalibr_rig_camchain(&exported, &transforms) {
                Ok(text) => outputs.files.push(OutputFile {
                    name: "camchain.yaml",
                    bytes: text.into_bytes(),
                }),
                Err(e @ ExportError::NotRepresentable { .. }) => {
                    outputs.skipped.push(("camchain.yaml", e.to_string()))
                }
                Err(e) => return Err(e).context("making camchain.yaml"),
            }
        }
    }
    outputs.files.push(OutputFile {
        name: "summary.txt",
        bytes: rig_summary(result).into_bytes(),
    });
    let report = collinear_report::render_rig_report(result, &ReportOptions::default())
        .context("making report.html")?;
    outputs.files.push(OutputFile {
        name: "report.html",
        bytes: report.into_bytes(),
    });
    Ok(outputs)
}

/// Metres per unit of a target's lengths, for the formats that are fixed to metres.
fn metres_per_unit(units: &str) -> Option<f64> {
    match units {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camchain_translations_are_in_metres() {
        assert_eq!(metres_per_unit("mm"), Some(1e-3));
        assert_eq!(metres_per_unit("m"), Some(1.0));
        assert_eq!(metres_per_unit("squares"), None);
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn images_belong_to_the_longest_matching_camera_name() {
        let cams = names(&["cam1", "cam10", "left"]);
        assert_eq!(
            camera_and_frame("cam10_003.png", &cams),
            Some((1, "003".into()))
        );
        assert_eq!(
            camera_and_frame("dir/cam1-7.jpg", &cams),
            Some((0, "7".into()))
        );
        assert_eq!(
            camera_and_frame("left01.jpg", &cams),
            Some((2, "01".into()))
        );
        assert_eq!(camera_and_frame("right01.jpg", &cams), None);
    }

    #[test]
    fn unmatched_names_and_repeated_frames_are_errors_that_name_the_images() {
        let cams = names(&["left", "right"]);
        let err = assign_images(&names(&["left01.jpg", "centre01.jpg"]), &cams)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("1 image(s)") && err.contains(": centre01.jpg;"),
            "{err}"
        );
        let err = assign_images(&names(&["left01.jpg", "right01.jpg", "left01.png"]), &cams)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("left01.jpg and left01.png") && err.contains("\"01\""),
            "{err}"
        );
        assert!(parse_camera_names("left").is_err());
        assert!(parse_camera_names("left,left").is_err());
        assert!(parse_camera_names("left,").is_err());
        assert_eq!(parse_camera_names(" a , b").unwrap(), names(&["a", "b"]));
    }

    /// The angle's sigma from a covariance with only the rotation block: for a rotation about
    /// z the gradient is e_z, so the sigma is the z angle-axis sigma.
    #[test]
    fn rotation_angle_sigma_is_the_component_along_the_axis() {
        let pose = Rigid3::new(
            collinear_geom::rotation::angle_axis_to_matrix(&Vector3::new(0.0, 0.0, 0.1)),
            Vector3::zeros(),
        );
        let mut covariance = Matrix6::zeros();
        covariance[(0, 0)] = 4e-6;
        covariance[(2, 2)] = 1e-6;
        let (angle, sigma) = rotation_angle(&pose, &covariance);
        assert!((angle - 0.1).abs() < 1e-12);
        assert!((sigma - 1e-3).abs() < 1e-12, "{sigma}");
    }
}
