//! The report's plots, each a [`crate::html::figure`] with a stable `data-plot` name, or a
//! sentence saying which part of the result file it would need.
//!
//! Pixel coordinates throughout: (0, 0) is the centre of the top-left pixel, u right, v down.

use collinear_camera::Camera;
use collinear_io::{CalibrationResult, CorrelationMatrix, ImageGrid, RadialBinRecord};
use nalgebra::Vector2;

use crate::distortion::{self, PinholeCore};
use crate::html::{absent, figure, short, sig};
use crate::svg::{nice_ticks, ColourMap, ColourScale, Margins, Plot};

/// Screen width of every plot, SVG user units (the page scales them down on narrow screens).
pub const PLOT_WIDTH: f64 = 760.0;

/// Line colours for several series (colour-blind friendly, Okabe-Ito).
pub const PALETTE: [&str; 8] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#000000", "#f0e442",
];

/// Margins of plots with a colour bar at the right.
fn bar_margins() -> Margins {
    Margins {
        right: 90.0,
        top: 34.0,
        ..Margins::default()
    }
}

fn sensor_size(result: &CalibrationResult) -> Option<(f64, f64)> {
    let s = result.camera.image_size;
    (s.width > 0 && s.height > 0).then(|| (f64::from(s.width), f64::from(s.height)))
}

/// Every (observed, residual) pair of the result, pixels.
pub fn all_residuals(result: &CalibrationResult) -> Vec<([f64; 2], [f64; 2])> {
    result
        .images
        .iter()
        .flat_map(|im| im.residuals.iter().map(|p| (p.observed_px, p.residual_px)))
        .filter(|(o, r)| o.iter().chain(r).all(|v| v.is_finite()))
        .collect()
}

/// The `q`-quantile (0..1) of `values` (finite ones), or `None` when there are none.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    Some(v[k])
}

/// A round multiplier (1, 2 or 5 x 10^k, at most `target`) for drawing vectors: people read
/// "x200" more easily than "x187.3".
pub fn round_scale(target: f64) -> f64 {
    if !(target.is_finite() && target > 0.0) {
        return 1.0;
    }
    let magnitude = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s <= target)
        .unwrap_or(magnitude)
}

/// A round reference length near `value` for a legend arrow.
fn round_length(value: f64) -> f64 {
    let (ticks, step) = nice_ticks(0.0, value.max(f64::MIN_POSITIVE), 3);
    ticks.last().copied().filter(|t| *t > 0.0).unwrap_or(step)
}

/// The legend arrow of a vector plot, in the top margin: `length_px` data pixels drawn
/// `scale` times longer.
fn legend_arrow(plot: &mut Plot, length: f64, scale: f64, what: &str) {
    let x0 = plot.margins.left;
    let y = plot.margins.top - 14.0;
    let screen = plot.x.map_length(length * scale);
    plot.screen_arrow((x0, y), (x0 + screen, y), "#000");
    plot.screen_text(
        x0 + screen + 6.0,
        y + 4.0,
        &format!(
            "{} px {what} (drawn x{})",
            short(length, 2),
            short(scale, 3)
        ),
        11.0,
        "start",
        "#000",
    );
}

/// Residual vectors over the sensor, at the observed positions, with the rejected
/// observations marked.
pub fn residual_vectors(result: &CalibrationResult) -> String {
    let residuals = all_residuals(result);
    let Some((w, h)) = sensor_size(result) else {
        return absent("Residual vectors: the camera has no image size.");
    };
    if residuals.is_empty() {
        return absent(
            "Residual vectors: this result file has no per-point residuals \
             (images[].residuals); re-run the calibration with a collinear that writes them.",
        );
    }
    let lengths: Vec<f64> = residuals
        .iter()
        .map(|(_, r)| (r[0] * r[0] + r[1] * r[1]).sqrt())
        .collect();
    let p95 = quantile(&lengths, 0.95).unwrap_or(1.0).max(1e-12);
    // The 95th-percentile residual is drawn about 4% of the sensor width long.
    let scale = round_scale(0.04 * w / p95);
    let mut plot = Plot::sensor(PLOT_WIDTH, bar_margins(), w, h);
    plot.rect(-0.5, -0.5, w - 0.5, h - 0.5, "#fafafa", "none");
    for (o, r) in &residuals {
        plot.arrow(o[0], o[1], r[0], r[1], scale, "#0072b2");
    }
    for rej in &result.rejected {
        let o = rej.observed_px;
        plot.circle(o[0], o[1], 4.0, "none", "#d00");
        // Gross errors are tens of pixels: drawn to the same scale they would cross the whole
        // sensor, so only their direction is shown, 30 screen px long.
        let [du, dv] = rej.residual_px;
        let len = du.hypot(dv);
        if len > 0.0 {
            let k = plot.x.map_length(1.0).abs().max(f64::MIN_POSITIVE);
            plot.arrow(o[0], o[1], du / len, dv / len, 30.0 / k, "#d00");
        }
    }
    plot.axes("u (px)", "v (px)");
    legend_arrow(&mut plot, round_length(p95), scale, "residual");
    let caption = format!(
        "Residual vectors (observed - projected) of {} observations at their observed \
         positions, drawn {}x longer than they are (the arrow above the plot is the scale). \
         The {} observations removed as gross errors are circled in red, with a red arrow \
         in the direction of their residual (not to scale). 95% of the residuals are \
         shorter than {} px. Residuals that line up in a pattern (swirls, radial rows) are \
         unmodelled distortion; random directions are noise.",
        residuals.len(),
        short(scale, 3),
        result.rejected.len(),
        sig(p95, 2)
    );
    figure("residual-vectors", &plot.finish(), &caption)
}

/// Mean radial residual of the final model in `bins` equal-count rings, from the per-point
/// residuals: the fallback when the result has no model-selection table.
pub fn radial_bins_from_residuals(
    result: &CalibrationResult,
    core: &PinholeCore,
    bins: usize,
) -> Vec<RadialBinRecord> {
    let mut points: Vec<(f64, f64)> = all_residuals(result)
        .iter()
        .filter_map(|(o, r)| {
            let d = Vector2::new(o[0] - core.cx, o[1] - core.cy);
            let radius = d.norm();
            (radius > 0.0).then(|| (radius, Vector2::new(r[0], r[1]).dot(&(d / radius))))
        })
        .collect();
    if points.len() < 2 * bins.max(1) {
        return Vec::new();
    }
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = points.len();
    (0..bins)
        .filter_map(|b| {
            let chunk = &points[b * n / bins..(b + 1) * n / bins];
            let count = chunk.len();
            if count < 2 {
                return None;
            }
            let mean = chunk.iter().map(|p| p.1).sum::<f64>() / count as f64;
            let var = chunk.iter().map(|p| (p.1 - mean).powi(2)).sum::<f64>() / (count - 1) as f64;
            Some(RadialBinRecord {
                r_min_px: chunk[0].0,
                r_max_px: chunk[count - 1].0,
                count,
                mean_px: mean,
                std_error_px: (var / count as f64).sqrt(),
            })
        })
        .collect()
}

/// Binned radial residual vs radius, one series per model tried.
pub fn radial_residuals(result: &CalibrationResult, camera: Option<&Camera>) -> String {
    let mut series: Vec<(String, Vec<RadialBinRecord>)> = result
        .models_tried
        .iter()
        .filter(|m| !m.radial_bins.is_empty())
        .map(|m| {
            let label = if m.chosen {
                format!("{} (chosen)", m.model)
            } else {
                m.model.clone()
            };
            (label, m.radial_bins.clone())
        })
        .collect();
    let mut source = "for each model tried by model selection";
    if series.is_empty() {
        if let Some(core) = camera.and_then(PinholeCore::of) {
            let bins = radial_bins_from_residuals(result, &core, 10);
            if !bins.is_empty() {
                series.push((format!("{} (final)", result.camera.model), bins));
                source = "for the final model only, computed from the per-point residuals \
                          (this result file has no model-selection table)";
            }
        }
    }
    if series.is_empty() {
        return absent(
            "Radial residual vs radius: this result file has neither the binned radial \
             residuals of the models tried (models_tried[].radial_bins) nor per-point residuals.",
        );
    }
    let all = series.iter().flat_map(|(_, b)| b.iter());
    let (mut r_max, mut y_lo, mut y_hi) = (1.0f64, 0.0f64, 0.0f64);
    for b in all {
        if b.r_max_px.is_finite() {
            r_max = r_max.max(b.r_max_px);
        }
        let e = if b.std_error_px.is_finite() {
            b.std_error_px
        } else {
            0.0
        };
        if b.mean_px.is_finite() {
            y_lo = y_lo.min(b.mean_px - e);
            y_hi = y_hi.max(b.mean_px + e);
        }
    }
    let pad = 0.1 * (y_hi - y_lo).max(1e-3);
    let legend_rows = series.len().div_ceil(3) as f64;
    let margins = Margins {
        top: 16.0 + 16.0 * legend_rows,
        ..Margins::default()
    };
    let mut plot = Plot::new(
        PLOT_WIDTH,
        360.0 + 16.0 * legend_rows,
        margins,
        (0.0, r_max * 1.02),
        (y_lo - pad, y_hi + pad),
    );
    plot.line(&[(0.0, 0.0), (r_max * 1.02, 0.0)], "#888", 1.0, true);
    for (k, (label, bins)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let centres: Vec<(f64, f64)> = bins
            .iter()
            .map(|b| (0.5 * (b.r_min_px + b.r_max_px), b.mean_px))
            .collect();
        plot.line(&centres, colour, 1.5, false);
        for (b, &(x, y)) in bins.iter().zip(&centres) {
            plot.line(
                &[(x, y - b.std_error_px), (x, y + b.std_error_px)],
                colour,
                1.0,
                false,
            );
            plot.circle(x, y, 2.5, colour, "none");
        }
        let (col, row) = ((k % 3) as f64, (k / 3) as f64);
        let lx = plot.margins.left + col * 220.0;
        let ly = 14.0 + row * 16.0;
        plot.raw(&format!(
            "<rect x=\"{lx}\" y=\"{}\" width=\"14\" height=\"4\" fill=\"{colour}\"/>",
            ly - 4.0
        ));
        plot.screen_text(lx + 18.0, ly, label, 11.0, "start", "#000");
    }
    plot.axes(
        "radius from the principal point (px)",
        "mean radial residual (px)",
    );
    let caption = format!(
        "Mean radial residual (observed - projected, positive outwards) in rings of equal \
         count around the principal point, {source}; bars are one standard error. A model \
         whose curve bends away from zero at large radii has too few radial terms."
    );
    figure("radial-residuals", &plot.finish(), &caption)
}

/// Displacement vs radius from the camera model.
pub fn distortion_profile(camera: &Camera) -> String {
    let Some(core) = PinholeCore::of(camera) else {
        return absent("Distortion profile: the camera has no focal length / principal point.");
    };
    let corner = distortion::corner_radius(camera, &core);
    let radii: Vec<f64> = (0..=120).map(|k| corner * f64::from(k) / 120.0).collect();
    let profile = distortion::radial_profile(camera, &core, &radii, 16);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (a, b, c) in profile.iter().flatten() {
        lo = lo.min(a.min(*b));
        hi = hi.max(a.max(*c));
    }
    let pad = 0.08 * (hi - lo).max(1e-3);
    let mut plot = Plot::new(
        PLOT_WIDTH,
        360.0,
        Margins::default(),
        (0.0, corner),
        (lo - pad, hi + pad),
    );
    let band: Vec<(f64, f64)> = radii
        .iter()
        .zip(&profile)
        .filter_map(|(r, p)| p.map(|(_, _, max)| (*r, max)))
        .chain(
            radii
                .iter()
                .zip(&profile)
                .rev()
                .filter_map(|(r, p)| p.map(|(_, min, _)| (*r, min))),
        )
        .collect();
    plot.polygon(&band, "#0072b2", 0.2);
    plot.line(&[(0.0, 0.0), (corner, 0.0)], "#888", 1.0, true);
    let mean: Vec<(f64, f64)> = radii
        .iter()
        .zip(&profile)
        .map(|(r, p)| (*r, p.map_or(f64::NAN, |(m, _, _)| m)))
        .collect();
    plot.line(&mean, "#0072b2", 2.0, false);
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    let edge = [
        core.cx + 0.5,
        w - 0.5 - core.cx,
        core.cy + 0.5,
        h - 0.5 - core.cy,
    ]
    .iter()
    .copied()
    .fold(f64::INFINITY, f64::min);
    if edge.is_finite() && edge > 0.0 && edge < corner {
        plot.line(&[(edge, lo - pad), (edge, hi + pad)], "#555", 1.0, true);
        plot.text(
            edge,
            0.5 * (lo + hi),
            " nearest edge",
            10.0,
            "start",
            "#555",
        );
    }
    plot.axes(
        "ideal radius from the principal point (px)",
        "radial displacement (px)",
    );
    let at_corner = profile.last().copied().flatten().map(|p| p.0);
    let caption = format!(
        "Distortion profile of {}: how far the lens moves a point radially (positive outwards) \
         from where an ideal pinhole camera with the same focal length and principal point \
         would image it, mean over 16 directions (line) and their range (band; a wide band \
         means decentering or affinity). At the corner ({} px from the principal point) the \
         displacement is {} px.",
        camera.model.name(),
        sig(corner, 4),
        at_corner.map_or("not defined".to_string(), |d| sig(d, 3))
    );
    figure("distortion-profile", &plot.finish(), &caption)
}

/// The distortion vector field over the sensor, with its magnitude as a heat map.
pub fn distortion_field(camera: &Camera) -> String {
    let Some(core) = PinholeCore::of(camera) else {
        return absent("Distortion field: the camera has no focal length / principal point.");
    };
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    let cols = 24usize;
    let rows = ((cols as f64 * h / w).round() as usize).max(2);
    let mut vectors = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            let px = Vector2::new(
                (i as f64 + 0.5) * w / cols as f64 - 0.5,
                (j as f64 + 0.5) * h / rows as f64 - 0.5,
            );
            vectors.push((px, distortion::displacement_at_pixel(camera, &core, &px)));
        }
    }
    let magnitudes: Vec<Option<f64>> = vectors.iter().map(|(_, d)| d.map(|d| d.norm())).collect();
    let scale = ColourScale::over(ColourMap::Viridis, magnitudes.iter().flatten().copied());
    let max = magnitudes.iter().flatten().copied().fold(0.0, f64::max);
    let mut plot = Plot::sensor(PLOT_WIDTH, bar_margins(), w, h);
    plot.heatmap(
        cols,
        rows,
        &magnitudes,
        ((-0.5, w - 0.5), (-0.5, h - 0.5)),
        &scale,
    );
    // The longest arrow spans 90% of a cell.
    let arrow_scale = if max > 0.0 {
        0.9 * (w / cols as f64) / max
    } else {
        1.0
    };
    let arrow_scale = round_scale(arrow_scale);
    for (px, d) in &vectors {
        if let Some(d) = d {
            // Arrows point from the ideal pinhole position towards where the lens images it.
            plot.arrow(
                px.x - arrow_scale * d.x,
                px.y - arrow_scale * d.y,
                d.x,
                d.y,
                arrow_scale,
                "#fff",
            );
        }
    }
    plot.axes("u (px)", "v (px)");
    plot.colour_bar(&scale, "displacement (px)");
    legend_arrow(&mut plot, round_length(max), arrow_scale, "displacement");
    let caption = format!(
        "Distortion vector field of {}: at each pixel, an arrow from where an ideal pinhole \
         camera would image the ray to where the lens images it, drawn {}x longer than it is; \
         the colour is the length. Largest displacement on the sensor: {} px.",
        camera.model.name(),
        short(arrow_scale, 3),
        sig(max, 3)
    );
    figure("distortion-field", &plot.finish(), &caption)
}

/// Whether a grid's value count matches its shape (a malformed file must not panic the report).
pub fn grid_ok(grid: &ImageGrid) -> bool {
    grid.cols > 0 && grid.rows > 0 && grid.values.len() == grid.cols * grid.rows
}

fn grid_plot(
    result: &CalibrationResult,
    grid: &ImageGrid,
    levels: Option<usize>,
    label: &str,
) -> Option<Plot> {
    let (w, h) = sensor_size(result)?;
    let mut scale = ColourScale::over(ColourMap::Viridis, grid.values.iter().flatten().copied());
    if let Some(max_bands) = levels {
        // Bands with round edges, like the levels of a filled contour plot.
        let (_, step) = nice_ticks(scale.vmin, scale.vmax, max_bands + 1);
        scale.vmin = (scale.vmin / step).floor() * step;
        scale.vmax = ((scale.vmax / step).ceil() * step).max(scale.vmin + step);
        scale.levels = Some((((scale.vmax - scale.vmin) / step).round() as usize).max(1));
    }
    let mut plot = Plot::sensor(PLOT_WIDTH, bar_margins(), w, h);
    plot.rect(-0.5, -0.5, w - 0.5, h - 0.5, "#ddd", "none");
    plot.heatmap(
        grid.cols,
        grid.rows,
        &grid.values,
        ((-0.5, w - 0.5), (-0.5, h - 0.5)),
        &scale,
    );
    plot.axes("u (px)", "v (px)");
    plot.colour_bar(&scale, label);
    Some(plot)
}

/// Observations per cell of the sensor: the result's coverage grid, else counted here from the
/// per-point residuals' observed positions.
pub fn coverage(result: &CalibrationResult) -> String {
    let Some((w, h)) = sensor_size(result) else {
        return absent("Sensor coverage: the camera has no image size.");
    };
    let observed: Vec<[f64; 2]> = all_residuals(result).iter().map(|(o, _)| *o).collect();
    let (grid, fraction, source) = match &result.diagnostics {
        Some(d) if grid_ok(&d.coverage) => (
            d.coverage.clone(),
            d.coverage_fraction,
            "the calibration's capture diagnostics",
        ),
        Some(_) | None if !observed.is_empty() => {
            let grid = count_grid(&observed, w, h, 16, 12);
            let filled = grid
                .values
                .iter()
                .filter(|v| v.is_some_and(|c| c > 0.0))
                .count();
            let fraction = filled as f64 / grid.values.len() as f64;
            (grid, fraction, "counted by the report from the observed positions (the result file has no capture diagnostics)")
        }
        _ => {
            return absent(
                "Sensor coverage: this result file has neither capture diagnostics \
                 (diagnostics.coverage) nor per-point residuals to count observations from.",
            )
        }
    };
    let Some(mut plot) = grid_plot(result, &grid, None, "observations per cell") else {
        return absent("Sensor coverage: the camera has no image size.");
    };
    for o in observed.iter().take(20_000) {
        plot.circle(o[0], o[1], 0.8, "#fff", "none");
    }
    let caption = format!(
        "Sensor coverage: observations per cell of a {} x {} grid ({source}), with every \
         observation as a white dot. {}% of the cells have at least one observation; empty \
         cells (grey) are where the lens model is extrapolated, not measured.",
        grid.cols,
        grid.rows,
        sig(100.0 * fraction, 3)
    );
    figure("coverage", &plot.finish(), &caption)
}

/// Counts points per cell of a `cols` x `rows` grid over a `w` x `h` sensor (cells as
/// [`ImageGrid`] defines them).
pub fn count_grid(points: &[[f64; 2]], w: f64, h: f64, cols: usize, rows: usize) -> ImageGrid {
    let mut counts = vec![0.0; cols * rows];
    for p in points {
        let i = ((p[0] + 0.5) / w * cols as f64).floor();
        let j = ((p[1] + 0.5) / h * rows as f64).floor();
        if i >= 0.0 && j >= 0.0 && (i as usize) < cols && (j as usize) < rows {
            counts[j as usize * cols + i as usize] += 1.0;
        }
    }
    ImageGrid {
        cols,
        rows,
        values: counts.into_iter().map(Some).collect(),
    }
}

/// Projection uncertainty over the image, in bands.
pub fn projection_uncertainty(result: &CalibrationResult) -> String {
    let Some(pu) = &result.projection_uncertainty else {
        return absent(
            "Projection uncertainty: this result file has no projection_uncertainty section \
             (it comes from the analysis of a psc calibration).",
        );
    };
    if !grid_ok(&pu.grid) {
        return absent(&format!(
            "Projection uncertainty: the grid in the result file is malformed ({} x {} cells \
             but {} values).",
            pu.grid.cols,
            pu.grid.rows,
            pu.grid.values.len()
        ));
    }
    let Some(plot) = grid_plot(result, &pu.grid, Some(8), "sigma of a projection (px)") else {
        return absent("Projection uncertainty: the camera has no image size.");
    };
    let distance = if pu.distance == 0.0 {
        "at infinity".to_string()
    } else {
        format!("at {} {}", sig(pu.distance, 4), result.units)
    };
    let mut mc = pu.monte_carlo_rms_px.map_or(String::new(), |m| {
        format!(" A Monte Carlo check gave an rms of {} px.", sig(m, 3))
    });
    if let Some(naive) = pu.camera_frame_rms_px {
        mc.push_str(&format!(
            " Holding the ray fixed in the camera frame (no rotation absorbed) gives the \
             larger rms of {} px.",
            sig(naive, 3)
        ));
    }
    let caption = format!(
        "Projection uncertainty: standard deviation (one coordinate, px) of where a point {distance} \
         projects, propagated from the calibration's covariance ({}), in 8 bands. Over the image: \
         rms {} px, worst {} px.{mc} Where it is large, images with the target there would help.",
        pu.method,
        sig(pu.rms_px, 3),
        sig(pu.max_px, 3)
    );
    figure("projection-uncertainty", &plot.finish(), &caption)
}

/// Cross-validation difference over the image.
pub fn cross_validation(result: &CalibrationResult) -> String {
    let Some(cv) = &result.cross_validation else {
        return absent(
            "Cross-validation: this result file has no cross_validation section (calibrations \
             on two disjoint halves of the images, compared).",
        );
    };
    if !grid_ok(&cv.difference) {
        return absent("Cross-validation: the difference grid in the result file is malformed.");
    }
    let Some(plot) = grid_plot(
        result,
        &cv.difference,
        Some(8),
        "|projection difference| (px)",
    ) else {
        return absent("Cross-validation: the camera has no image size.");
    };
    let predicted = cv.predicted_rms_px.map_or(String::new(), |p| {
        format!(
            " The two halves' own uncertainties predict an rms of {} px; a measured difference \
             well above that means a model error the uncertainty does not see.",
            sig(p, 3)
        )
    });
    let mut predicted = predicted;
    if let Some([lo, hi]) = cv.expected_range_px {
        predicted.push_str(&format!(
            " Expected range of the rms if the model and sigmas are right: [{}, {}] px{}.",
            sig(lo, 3),
            sig(hi, 3),
            cv.effective_dof.map_or(String::new(), |d| format!(
                " ({} effective degrees of freedom)",
                sig(d, 3)
            ))
        ));
    }
    match cv.consistent {
        Some(true) => predicted.push_str(" The halves agree within their uncertainty."),
        Some(false) => predicted.push_str(
            " The halves disagree beyond their uncertainty: the model or the capture has a \
             problem the statistics do not show.",
        ),
        None => {}
    }
    let caption = format!(
        "Cross-validation: how far apart the calibrations of two disjoint halves of the images \
         ({}; {} and {} images) project each pixel{}. rms {} px, worst {} px.{predicted}",
        cv.split,
        cv.halves[0].len(),
        cv.halves[1].len(),
        if cv.fit_rotation {
            ", after fitting the rotation between their camera frames"
        } else {
            ""
        },
        sig(cv.rms_px, 3),
        sig(cv.max_px, 3)
    );
    figure("cross-validation", &plot.finish(), &caption)
}

/// |rho| above which a correlation is called out: the parameters can hardly be told apart by
/// this capture.
pub const STRONG_CORRELATION: f64 = 0.95;

/// The strongly correlated pairs (i < j) of a well-formed correlation matrix.
pub fn strong_pairs(c: &CorrelationMatrix) -> Vec<(usize, usize, f64)> {
    let n = c.names.len();
    if c.values.len() != n * n {
        return Vec::new();
    }
    let mut out = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let rho = c.values[i * n + j];
            if rho.abs() > STRONG_CORRELATION {
                out.push((i, j, rho));
            }
        }
    }
    out
}

/// The correlation matrix as a heat map, strong correlations outlined.
pub fn correlations(result: &CalibrationResult) -> String {
    let Some(c) = &result.correlations else {
        return absent("Correlation matrix: this result file has no correlations section.");
    };
    let n = c.names.len();
    if n == 0 || c.values.len() != n * n {
        return absent(&format!(
            "Correlation matrix: malformed in the result file ({} names, {} values).",
            n,
            c.values.len()
        ));
    }
    let cell = (520.0 / n as f64).clamp(18.0, 48.0);
    let margins = Margins {
        left: 70.0,
        right: 90.0,
        top: 16.0,
        bottom: 60.0,
    };
    let size = cell * n as f64;
    let mut plot = Plot::new(
        margins.left + size + margins.right,
        margins.top + size + margins.bottom,
        margins,
        (0.0, n as f64),
        (n as f64, 0.0),
    );
    let scale = ColourScale {
        map: ColourMap::Diverging,
        vmin: -1.0,
        vmax: 1.0,
        levels: None,
    };
    let values: Vec<Option<f64>> = c.values.iter().map(|v| Some(*v)).collect();
    plot.heatmap(n, n, &values, ((0.0, n as f64), (0.0, n as f64)), &scale);
    let strong = strong_pairs(c);
    for &(i, j, _) in &strong {
        for (a, b) in [(i, j), (j, i)] {
            plot.rect(
                b as f64,
                a as f64,
                b as f64 + 1.0,
                a as f64 + 1.0,
                "none",
                "#000",
            );
            plot.rect(
                b as f64 + 0.06,
                a as f64 + 0.06,
                b as f64 + 0.94,
                a as f64 + 0.94,
                "none",
                "#000",
            );
        }
    }
    let font = (cell * 0.32).clamp(7.0, 12.0);
    for i in 0..n {
        for j in 0..n {
            let rho = c.values[i * n + j];
            let ink = if rho.abs() > 0.6 { "#fff" } else { "#000" };
            if n <= 16 && rho.is_finite() {
                plot.text(
                    j as f64 + 0.5,
                    i as f64 + 0.62,
                    &format!("{rho:.2}"),
                    font,
                    "middle",
                    ink,
                );
            }
        }
        let name = shorten(&c.names[i], 9);
        let (sx, sy) = plot.at(0.0, i as f64 + 0.5);
        plot.screen_text(sx - 6.0, sy + 4.0, &name, 11.0, "end", "#000");
        let (cx, cy) = plot.at(i as f64 + 0.5, n as f64);
        plot.raw(&format!(
            "<text transform=\"translate({:.1},{:.1}) rotate(-45)\" text-anchor=\"end\" font-size=\"11\">{}</text>",
            cx + 4.0,
            cy + 10.0,
            crate::html::escape(&name)
        ));
    }
    plot.colour_bar(&scale, "correlation");
    let called_out = if strong.is_empty() {
        format!("No pair exceeds |rho| = {STRONG_CORRELATION}.")
    } else {
        let pairs: Vec<String> = strong
            .iter()
            .map(|&(i, j, rho)| format!("{}-{} ({rho:.3})", c.names[i], c.names[j]))
            .collect();
        format!(
            "Outlined: |rho| > {STRONG_CORRELATION}: {}. Such parameters trade off against each \
             other; more varied viewing angles (tilted and rotated target) decouple them.",
            pairs.join(", ")
        )
    };
    let caption = format!("Correlation matrix of the estimated intrinsics. {called_out}");
    figure("correlations", &plot.finish(), &caption)
}

/// Shortens a label to `max` characters with an ellipsis.
pub fn shorten(text: &str, max: usize) -> String {
    if text.chars().count() <= max {
        return text.to_string();
    }
    let head: String = text.chars().take(max.saturating_sub(1)).collect();
    format!("{head}…")
}

/// One row of an RMS bar chart.
#[derive(Clone, Debug, PartialEq)]
pub struct RmsBar {
    /// Row label (an image name; escaped when drawn).
    pub label: String,
    /// RMS, pixels; `None` for an image left out of the adjustment.
    pub rms_px: Option<f64>,
    pub colour: &'static str,
    /// Rows of one group (a frame of a rig) share a background band; groups alternate.
    pub group: usize,
    /// Outlined in red (an image far above the rest).
    pub flagged: bool,
}

/// Horizontal RMS bars, one row per [`RmsBar`], with the overall RMS as a dashed line and an
/// optional colour legend (label, colour) above the plot.
pub fn rms_bars(bars: &[RmsBar], overall_px: f64, legend: &[(String, &str)]) -> Plot {
    let n = bars.len();
    let longest = bars
        .iter()
        .map(|b| shorten(&b.label, 28).chars().count())
        .max()
        .unwrap_or(4);
    let margins = Margins {
        left: (longest as f64 * 6.6 + 12.0).clamp(60.0, 210.0),
        top: if legend.is_empty() { 10.0 } else { 28.0 },
        ..Margins::default()
    };
    let x_max = bars
        .iter()
        .filter_map(|b| b.rms_px)
        .chain([overall_px])
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-6)
        * 1.1;
    let height = margins.top + margins.bottom + 18.0 * n as f64;
    let mut plot = Plot::new(PLOT_WIDTH, height, margins, (0.0, x_max), (n as f64, 0.0));
    // One band under each run of rows of an odd group.
    let mut start = 0;
    for k in 1..=n {
        if k == n || bars[k].group != bars[start].group {
            if bars[start].group % 2 == 1 {
                plot.rect(0.0, start as f64, x_max, k as f64, "#f0f0f0", "none");
            }
            start = k;
        }
    }
    for (k, bar) in bars.iter().enumerate() {
        let y = k as f64;
        match bar.rms_px {
            Some(rms) if rms.is_finite() => {
                let stroke = if bar.flagged { "#d00" } else { "none" };
                plot.rect(0.0, y + 0.15, rms, y + 0.85, bar.colour, stroke);
            }
            Some(_) => plot.text(0.0, y + 0.5, " n/a", 10.0, "start", "#555"),
            None => plot.text(0.0, y + 0.5, " left out", 10.0, "start", "#555"),
        }
        let (_, sy) = plot.at(0.0, y + 0.5);
        plot.screen_text(
            margins.left - 6.0,
            sy + 4.0,
            &shorten(&bar.label, 28),
            11.0,
            "end",
            "#000",
        );
    }
    if overall_px.is_finite() {
        plot.line(
            &[(overall_px, 0.0), (overall_px, n as f64)],
            "#000",
            1.0,
            true,
        );
    }
    let mut lx = margins.left;
    for (label, colour) in legend {
        plot.raw(&format!(
            "<rect x=\"{lx}\" y=\"8\" width=\"14\" height=\"10\" fill=\"{colour}\"/>"
        ));
        plot.screen_text(lx + 18.0, 17.0, &shorten(label, 20), 11.0, "start", "#000");
        lx += 30.0 + 6.6 * shorten(label, 20).chars().count() as f64;
    }
    // Image names label the rows, so the y axis has no ticks.
    plot.x_axis_only("RMS reprojection error (px)");
    plot
}

/// Per-image RMS as horizontal bars.
pub fn per_image_rms(result: &CalibrationResult) -> String {
    if result.images.is_empty() {
        return absent("Per-image RMS: the result has no images.");
    }
    let bars: Vec<RmsBar> = result
        .images
        .iter()
        .map(|image| RmsBar {
            label: image.name.clone(),
            rms_px: image.cam_from_world.is_some().then_some(image.rms_px),
            colour: if image.rms_px > 2.0 * result.rms_px {
                "#d55e00"
            } else {
                "#0072b2"
            },
            group: 0,
            flagged: false,
        })
        .collect();
    let plot = rms_bars(&bars, result.rms_px, &[]);
    let caption = format!(
        "RMS reprojection error of each image (bars; orange: more than twice the overall \
         {} px, the dashed line). An image far above the others has a detection problem or \
         moved during exposure: look at it, and drop it if it is bad.",
        sig(result.rms_px, 3)
    );
    figure("per-image-rms", &plot.finish(), &caption)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_scales_and_quantiles() {
        assert_eq!(round_scale(187.3), 100.0);
        assert_eq!(round_scale(230.0), 200.0);
        assert_eq!(round_scale(5.0), 5.0);
        assert_eq!(round_scale(0.0), 1.0);
        assert_eq!(quantile(&[3.0, 1.0, 2.0, f64::NAN], 0.5), Some(2.0));
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(shorten("abcdef", 4), "abc…");
        assert_eq!(shorten("abc", 4), "abc");
    }

    #[test]
    fn count_grid_puts_points_in_the_cells_the_format_defines() {
        // 100 x 50 sensor, 4 x 2 cells of 25 x 25 px; pixel -0.5 is the left edge.
        let g = count_grid(
            &[
                [-0.5, -0.5],
                [24.4, 0.0],
                [24.6, 0.0],
                [99.4, 49.4],
                [200.0, 0.0],
            ],
            100.0,
            50.0,
            4,
            2,
        );
        assert_eq!(g.values[0], Some(2.0));
        assert_eq!(g.values[1], Some(1.0));
        assert_eq!(g.values[7], Some(1.0));
        assert_eq!(g.values.iter().flatten().sum::<f64>(), 4.0);
    }
}
