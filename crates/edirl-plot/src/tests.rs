use super::*;
use edirl_envs::maze::MazeLayout;

fn decode(p: &Path) -> image::RgbImage {
    image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())).to_rgb8()
}

fn px(img: &image::RgbImage, (x, y): (i32, i32)) -> (u8, u8, u8) {
    let p = img.get_pixel(x as u32, y as u32);
    (p[0], p[1], p[2])
}

fn no_temp_files(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

/// A path of the original maze from the start: east along row 1, then south to the goal (6, 2).
fn path_to_goal() -> Vec<usize> {
    let s = |x: usize, y: usize| y * 9 + x;
    vec![s(1, 1), s(2, 1), s(3, 1), s(4, 1), s(5, 1), s(6, 1), s(6, 1), s(6, 2), s(6, 2)]
}

fn tiny3() -> MazeLayout {
    MazeLayout::parse("###\n#S#\n###\n").unwrap()
}

#[test]
fn heat_colour_endpoints_and_odd_inputs() {
    assert_eq!(heat_colour(0.0), (0, 0, 0));
    assert_eq!(heat_colour(0.5), (255, 0, 0));
    assert_eq!(heat_colour(1.0), (255, 255, 255));
    assert_eq!(heat_colour(0.25), (128, 0, 0));
    assert_eq!(heat_colour(0.75), (255, 128, 128));
    assert_eq!(heat_colour(-3.0), (0, 0, 0));
    assert_eq!(heat_colour(7.0), (255, 255, 255));
    assert_eq!(heat_colour(f64::INFINITY), (255, 255, 255));
    assert_eq!(heat_colour(f64::NAN), (128, 128, 128));
}

#[test]
fn min_max_rounded_by_hand() {
    let all = [true; 5];
    assert_eq!(scale_min_max_rounded(&[1.0, 2.0, 3.0], &all), vec![0.0, 0.5, 1.0]);
    // (v - 2) / 8: 0.0, 0.125 -> 0.1, 0.25 -> 0.3 (half away from zero), 0.74 -> 0.7, 1.0.
    assert_eq!(scale_min_max_rounded(&[2.0, 3.0, 4.0, 7.92, 10.0], &all), vec![0.0, 0.1, 0.3, 0.7, 1.0]);
    // Negative values (lava) work the same way.
    assert_eq!(scale_min_max_rounded(&[-10.0, 0.0, 1.0], &all), vec![0.0, 0.9, 1.0]);
    // All equal: zeros.
    assert_eq!(scale_min_max_rounded(&[0.3, 0.3, 0.3], &all), vec![0.0; 3]);
    // Masked entries neither count for min/max nor get a value; a short mask masks the rest.
    let s = scale_min_max_rounded(&[100.0, 1.0, 3.0, -5.0], &[false, true, true]);
    assert!(s[0].is_nan() && s[3].is_nan());
    assert_eq!(&s[1..3], &[0.0, 1.0]);
    // NaN and infinities are ignored and come back as NaN.
    let s = scale_min_max_rounded(&[f64::NAN, 0.0, f64::INFINITY, 2.0, 1.0], &all);
    assert!(s[0].is_nan() && s[2].is_nan());
    assert_eq!((s[1], s[3], s[4]), (0.0, 1.0, 0.5));
    assert!(scale_min_max_rounded(&[f64::NAN; 3], &all).iter().all(|v| v.is_nan()));
    assert!(scale_min_max_rounded(&[], &[]).is_empty());
    // Extreme ranges stay within [0, 1].
    let s = scale_min_max_rounded(&[-f64::MAX, 0.0, f64::MAX], &all);
    assert!(s.iter().all(|v| (0.0..=1.0).contains(v)), "{s:?}");
}

#[test]
fn maze_png_has_the_expected_size_and_colours() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("maze.png");
    let m = MazeLayout::original();
    let back: Vec<usize> = path_to_goal().into_iter().rev().collect();
    maze_png(&p, &m, &[path_to_goal(), back, vec![]], Some("original")).unwrap();
    let img = decode(&p);
    assert_eq!(img.dimensions(), (9 * 48 + 16, 9 * 48 + 16 + TITLE_H));
    let g = Grid::fit((img.width(), img.height() - TITLE_H), 9, 9, 48);
    assert_eq!((g.cell, g.x0, g.y0), (48, PAD as i32, PAD as i32));
    let at = |s: usize, (dx, dy): (i32, i32)| {
        let (x, y) = g.corner(s);
        px(&img, (x + dx, y + dy + TITLE_H as i32))
    };
    assert_eq!(at(0, (24, 24)), (64, 64, 64), "wall");
    assert_eq!(at(6 * 9 + 6, (24, 24)), (46, 160, 67), "goal (6,6)");
    assert_eq!(at(4 * 9 + 1, (24, 24)), (232, 72, 28), "lava (1,4)");
    assert_eq!(at(7 * 9 + 7, (24, 24)), (255, 255, 255), "free (7,7)");
    // The trajectory passes through (3,1): some trajectory colour near the centre line.
    let hit = (10..38).any(|d| PALETTE.iter().any(|c| at(9 + 3, (d, d)) == (c.0, c.1, c.2)));
    assert!(hit, "no trajectory pixel in cell (3,1)");
    no_temp_files(dir.path());
}

#[test]
fn heatmap_cells_are_black_red_white() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sub/dir/heat.png");
    let m = MazeLayout::original();
    // Min 0 on most cells, (7,7) 1, (3,3) 0.5 after scaling; walls get absurd values that must not count.
    let mut v: Vec<f64> = m.cells.iter().map(|&c| if c == Cell::Wall { 1e6 } else { 0.0 }).collect();
    v[7 * 9 + 7] = 4.0;
    v[3 * 9 + 3] = 2.0;
    heatmap_png(&p, &m, &v, None, HeatScale::MinMaxRounded).unwrap();
    let img = decode(&p);
    assert_eq!(img.dimensions(), (9 * 48 + 16 + bar_width(48), 9 * 48 + 16));
    let g = heatmap_grid(img.dimensions(), &m, 48);
    assert_eq!(g.cell, 48);
    // Away from the number in the middle of the cell.
    let at = |s: usize| {
        let (x, y) = g.corner(s);
        px(&img, (x + 6, y + 6))
    };
    assert_eq!(at(2 * 9 + 2), (0, 0, 0));
    assert_eq!(at(3 * 9 + 3), (255, 0, 0));
    assert_eq!(at(7 * 9 + 7), (255, 255, 255));
    assert_eq!(at(0), (64, 64, 64), "wall");
    // The centre of a black cell carries white text ("0.0") or black background, nothing else.
    let (x, y) = g.centre(2 * 9 + 2);
    let c = px(&img, (x, y));
    assert!(c.0 == c.1 && c.1 == c.2, "grey level expected at the centre, got {c:?}");
    no_temp_files(&dir.path().join("sub/dir"));
}

#[test]
fn raw_scale_and_odd_values_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let m = MazeLayout::original();
    let n = m.cells.len();
    let mut v: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
    v[10] = f64::NAN;
    v[11] = f64::INFINITY;
    v[12] = -f64::INFINITY;
    for (i, scale) in [
        HeatScale::MinMaxRounded,
        HeatScale::Raw { lo: 0.0, hi: 0.3 },
        HeatScale::Raw { lo: 1.0, hi: 0.0 },
        HeatScale::Raw { lo: f64::NAN, hi: 1.0 },
        HeatScale::Raw { lo: 0.0, hi: f64::INFINITY },
    ]
    .into_iter()
    .enumerate()
    {
        let p = dir.path().join(format!("h{i}.png"));
        heatmap_png(&p, &m, &v, Some("odd"), scale).unwrap();
        decode(&p);
    }
    let p = dir.path().join("nan.png");
    heatmap_png(&p, &m, &vec![f64::NAN; n], None, HeatScale::MinMaxRounded).unwrap();
    let img = decode(&p);
    let g = heatmap_grid(img.dimensions(), &m, 48);
    let (x, y) = g.corner(10);
    assert_eq!(px(&img, (x + 6, y + 6)), (128, 128, 128), "NaN is grey");
    // 3x3 maze with a single free cell, and a 1x1 one.
    heatmap_png(&p, &tiny3(), &[0.0; 9], Some("3x3"), HeatScale::MinMaxRounded).unwrap();
    assert_eq!(decode(&p).dimensions(), (3 * 48 + 16 + bar_width(48), 3 * 48 + 16 + TITLE_H));
    let one = MazeLayout::parse("S").unwrap();
    heatmap_png(&p, &one, &[1.0], None, HeatScale::MinMaxRounded).unwrap();
    maze_png(&p, &one, &[vec![0, 0], vec![0]], None).unwrap();
    no_temp_files(dir.path());
}

#[test]
fn maze_odd_trajectories_do_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.png");
    let m = tiny3();
    maze_png(&p, &m, &[], None).unwrap();
    assert_eq!(decode(&p).dimensions(), (3 * 48 + 16, 3 * 48 + 16));
    maze_png(&p, &m, &[vec![], vec![4], vec![4, 4, 4]], Some("")).unwrap();
    assert_eq!(decode(&p).dimensions(), (3 * 48 + 16, 3 * 48 + 16), "an empty title takes no space");
    // Many overlapping trajectories, and non-adjacent jumps.
    let o = MazeLayout::original();
    let many: Vec<Vec<usize>> = (0..12).map(|_| path_to_goal()).chain([vec![10, 70, 10]]).collect();
    maze_png(&p, &o, &many, Some("many")).unwrap();
    // A big maze gets smaller cells.
    let big = MazeLayout::parse(&format!("S{}\n", ".".repeat(99))).unwrap();
    maze_png(&p, &big, &[(0..100).collect()], None).unwrap();
    assert_eq!(decode(&p).dimensions(), (100 * 19 + 16, 19 + 16));
    no_temp_files(dir.path());
}

#[test]
fn inconsistent_inputs_are_errors_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.png");
    let m = MazeLayout::original();
    let e = maze_png(&p, &m, &[vec![10, 81]], None).unwrap_err();
    assert!(matches!(e, PlotError::Input { .. }));
    let msg = e.to_string();
    assert!(msg.contains("bad.png") && msg.contains("trajectory 0, step 1: state 81"), "{msg}");
    let e = heatmap_png(&p, &m, &[0.0; 80], None, HeatScale::MinMaxRounded).unwrap_err().to_string();
    assert!(e.contains("80 values for a maze with 81 states"), "{e}");
    let broken = MazeLayout { width: 3, height: 3, cells: vec![Cell::Free; 8], start: (0, 0) };
    assert!(maze_png(&p, &broken, &[], None).is_err());
    let empty = MazeLayout { width: 0, height: 0, cells: vec![], start: (0, 0) };
    assert!(heatmap_png(&p, &empty, &[], None, HeatScale::MinMaxRounded).is_err());
    // A start outside the grid is only not drawn.
    let odd_start = MazeLayout { start: (20, 20), ..tiny3() };
    maze_png(&p, &odd_start, &[], None).unwrap();
    let panel = RoundPanel {
        label: "round 1".into(),
        maze: m.clone(),
        trajectories: vec![],
        mean: vec![0.0; 81],
        sd: Some(vec![0.0; 3]),
    };
    let e = rounds_figure_png(&p, "t", &[panel]).unwrap_err().to_string();
    assert!(e.contains("panel 1 (round 1): 3 sd values"), "{e}");
    let s = Series { name: "a".into(), x: vec![1.0, 2.0], mean: vec![1.0], se: None };
    assert!(line_plot_png(&p, "t", "x", "y", &[s]).is_err());
    // Writing onto a directory fails with an I/O error and leaves no temporary file.
    let d = dir.path().join("adir");
    std::fs::create_dir(&d).unwrap();
    let e = maze_png(&d, &m, &[], None).unwrap_err();
    assert!(matches!(e, PlotError::Io { .. }), "{e}");
    no_temp_files(dir.path());
}

fn panels(n: usize, with_sd: bool) -> Vec<RoundPanel> {
    let m = MazeLayout::original();
    (0..n)
        .map(|k| {
            let maze = if k == 0 { m.clone() } else { m.with_obstacles(&[3 * 9 + 5, 5 * 9 + 3]) };
            let mean: Vec<f64> = m.reward(1.0, -1.0).iter().map(|r| r * (k + 1) as f64 / n as f64).collect();
            RoundPanel {
                label: format!("round {}", k + 1),
                trajectories: vec![path_to_goal(), path_to_goal()],
                mean,
                sd: with_sd.then(|| (0..81).map(|i| 0.3 * (i % 7) as f64 / 7.0 / (k + 1) as f64).collect()),
                maze,
            }
        })
        .collect()
}

#[test]
fn rounds_figure_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rounds.png");
    let col_w = 9 * 48 + 16 + bar_width(48);
    let row_h = 9 * 48 + 16;
    rounds_figure_png(&p, "ED-BIRL", &panels(3, true)).unwrap();
    let (w, h) = decode(&p).dimensions();
    assert_eq!(h, 40 + 28 + 3 * row_h);
    assert!(w > 3 * col_w && w < 3 * col_w + 320, "{w}");
    rounds_figure_png(&p, "no sd", &panels(2, false)).unwrap();
    let (w2, h2) = decode(&p).dimensions();
    assert_eq!((w2, h2), (w - col_w, 40 + 28 + 2 * row_h));
    // Mixed sd / no sd, NaN values, a 3x3 maze in a row, and no panels at all.
    let mut mixed = panels(2, true);
    mixed[1].sd = None;
    mixed[0].mean[20] = f64::NAN;
    mixed.push(RoundPanel {
        label: "tiny".into(),
        maze: tiny3(),
        trajectories: vec![vec![]],
        mean: vec![f64::NAN; 9],
        sd: Some(vec![f64::NAN; 9]),
    });
    rounds_figure_png(&p, "mixed", &mixed).unwrap();
    decode(&p);
    rounds_figure_png(&p, "nothing", &[]).unwrap();
    assert_eq!(decode(&p).dimensions().1, 40);
    no_temp_files(dir.path());
}

#[test]
fn line_plots_with_odd_series() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("lines.png");
    let s = |name: &str, x: Vec<f64>, mean: Vec<f64>, se: Option<Vec<f64>>| Series { name: name.into(), x, mean, se };
    let cases: Vec<Vec<Series>> = vec![
        vec![
            s("ED-BIRL", vec![1.0, 2.0, 3.0], vec![0.5, 0.3, 0.1], Some(vec![0.05, 0.04, 0.02])),
            s("fixed", vec![1.0, 2.0, 3.0], vec![0.6, 0.55, 0.5], None),
        ],
        vec![s("single", vec![2.0], vec![3.0], Some(vec![0.0]))],
        vec![s("constant", vec![0.0, 1.0, 2.0], vec![0.0; 3], None)],
        vec![s(
            "nan",
            vec![0.0, f64::NAN, 2.0, 3.0],
            vec![1.0, 2.0, f64::NAN, 4.0],
            Some(vec![f64::NAN, 1.0, 1.0, -1.0]),
        )],
        vec![s("empty", vec![], vec![], None)],
        vec![s("all nan", vec![f64::NAN], vec![f64::NAN], None)],
        vec![s("huge", vec![0.0, 1.0], vec![-f64::MAX, f64::MAX], None)],
        vec![],
    ];
    for series in cases {
        line_plot_png(&p, "loss", "round", "loss", &series).unwrap();
        assert_eq!(decode(&p).dimensions(), (800, 500));
    }
    assert_eq!(axis_range([3.0].into_iter()), (2.5, 3.5));
    assert_eq!(axis_range([f64::NAN].into_iter()), (0.0, 1.0));
    let (a, b) = axis_range([0.0, 10.0].into_iter());
    assert!(a < 0.0 && b > 10.0 && b - a < 12.0);
    no_temp_files(dir.path());
}

/// Writes one example of every figure to /tmp/plot-examples for looking at:
/// `cargo test -p edirl-plot -- --ignored render_examples`.
#[test]
#[ignore]
fn render_examples() {
    let dir = Path::new("/tmp/plot-examples");
    let m = MazeLayout::original();
    let other = vec![10, 19, 28, 29, 38, 47, 56, 57, 58];
    maze_png(&dir.join("maze.png"), &m, &[path_to_goal(), other], Some("Original maze")).unwrap();
    let mut v = m.reward(1.0, -1.0);
    v[40] = f64::NAN;
    heatmap_png(&dir.join("heatmap.png"), &m, &v, Some("True reward (min-max scaled)"), HeatScale::MinMaxRounded)
        .unwrap();
    let sd: Vec<f64> = (0..81).map(|i| 0.3 * (i % 7) as f64 / 7.0).collect();
    heatmap_png(&dir.join("heatmap-raw.png"), &m, &sd, Some("Posterior sd"), HeatScale::Raw { lo: 0.0, hi: 0.3 })
        .unwrap();
    rounds_figure_png(&dir.join("rounds.png"), "ED-BIRL on the original maze", &panels(3, true)).unwrap();
    let series = vec![
        Series {
            name: "ED-BIRL".into(),
            x: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            mean: vec![0.8, 0.5, 0.3, 0.2, 0.15],
            se: Some(vec![0.1, 0.08, 0.05, 0.04, 0.03]),
        },
        Series {
            name: "domain randomisation".into(),
            x: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            mean: vec![0.8, 0.65, 0.55, 0.5, 0.45],
            se: Some(vec![0.1, 0.09, 0.07, 0.06, 0.06]),
        },
        Series {
            name: "fixed".into(),
            x: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            mean: vec![0.8, 0.75, 0.72, 0.7, 0.7],
            se: None,
        },
    ];
    line_plot_png(&dir.join("lines.png"), "Loss over rounds", "round", "loss", &series).unwrap();
    // Odd inputs.
    let single = Series { name: "one point".into(), x: vec![3.0], mean: vec![0.2], se: Some(vec![0.05]) };
    let flat = Series { name: "constant".into(), x: vec![1.0, 2.0, 4.0], mean: vec![0.2; 3], se: None };
    line_plot_png(&dir.join("odd-lines.png"), "Single point and constant", "x", "y", &[single, flat]).unwrap();
    let tiny = MazeLayout::parse("S.\n.G\n").unwrap();
    heatmap_png(&dir.join("odd-heatmap.png"), &tiny, &[0.0, f64::NAN, 2.0, 1.0], Some("2x2"), HeatScale::MinMaxRounded)
        .unwrap();
    maze_png(&dir.join("odd-maze.png"), &tiny3(), &[vec![], vec![4, 4]], Some("3x3")).unwrap();
}

#[test]
fn tick_labels_are_short() {
    use crate::axis_tick_label as tick_label;
    assert_eq!(tick_label(500000.0), "500k");
    assert_eq!(tick_label(1_500_000.0), "1.5M");
    assert_eq!(tick_label(3_000_000.0), "3M");
    assert_eq!(tick_label(2500.0), "2500");
    assert_eq!(tick_label(-12_500.0), "-12.5k");
    assert_eq!(tick_label(0.0), "0");
    assert_eq!(tick_label(0.25), "0.25");
    assert_eq!(tick_label(2.83), "2.83");
    assert_eq!(tick_label(0.1234), "0.123");
}
