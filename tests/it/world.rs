//! The synthetic world: houses, ground truth and the written Matterport layout.

use std::collections::HashMap;

use wayfinder::coco::{Dataset, Rle, RleCounts, Segmentation};
use wayfinder::matterport::{self, ScansDir};
use wayfinder::world::plan::RoomKind;
use wayfinder::world::{self, House, WorldConfig};

use crate::common::tiny_world;

#[test]
fn houses_have_rooms_of_distinct_kinds_furnished_where_they_belong() {
    let config = WorldConfig {
        min_rooms: 4,
        max_rooms: 7,
        ..tiny_world()
    };
    let mut seen: HashMap<RoomKind, usize> = HashMap::new();
    let mut with: HashMap<(RoomKind, &str), usize> = HashMap::new();
    for seed in 0..8 {
        let house = House::generate(seed, 0, &config);
        let n = house.storeys[0].plan.rooms.len();
        assert!((4..=7).contains(&n), "seed {seed}: {n} rooms");
        let kinds: std::collections::HashSet<_> =
            house.storeys[0].plan.rooms.iter().map(|r| r.kind).collect();
        assert!(
            kinds.contains(&RoomKind::LivingRoom)
                && kinds.contains(&RoomKind::Kitchen)
                && kinds.contains(&RoomKind::Bathroom)
        );
        for (i, room) in house.storeys[0].plan.rooms.iter().enumerate() {
            *seen.entry(room.kind).or_default() += 1;
            for class in [
                "bed",
                "toilet",
                "refrigerator",
                "counter",
                "sink",
                "couch",
                "dining table",
                "desk-stuff",
            ] {
                if house
                    .objects
                    .iter()
                    .any(|o| o.room == i && o.class == class)
                {
                    *with.entry((room.kind, class)).or_default() += 1;
                }
            }
        }
        // Every object class is one of the thesis's 43 and stands in its room.
        for o in &house.objects {
            assert!(
                wayfinder::classes::class_id(o.class).is_some(),
                "{}",
                o.class
            );
            if let Some(f) = o.footprint {
                let room = house.storeys[0].plan.rooms[o.room].rect.inflate(0.2);
                assert!(
                    f.inside(&room) || o.class == "door-stuff",
                    "{} outside its room",
                    o.class
                );
            }
        }
        // No bed outside a bedroom, no toilet outside a bathroom, no fridge outside a kitchen.
        for o in &house.objects {
            let kind = house.storeys[0].plan.rooms[o.room].kind;
            match o.class {
                "bed" => assert_eq!(kind, RoomKind::Bedroom),
                "toilet" => assert_eq!(kind, RoomKind::Bathroom),
                "refrigerator" | "oven" | "counter" => assert_eq!(kind, RoomKind::Kitchen),
                _ => {}
            }
        }
    }
    let share =
        |kind, class| with.get(&(kind, class)).copied().unwrap_or(0) as f64 / seen[&kind] as f64;
    assert!(
        share(RoomKind::Bedroom, "bed") >= 0.9,
        "beds: {}",
        share(RoomKind::Bedroom, "bed")
    );
    assert!(share(RoomKind::Bathroom, "toilet") >= 0.9);
    assert!(share(RoomKind::Bathroom, "sink") >= 0.8);
    assert!(share(RoomKind::Kitchen, "refrigerator") >= 0.9);
    assert!(share(RoomKind::Kitchen, "counter") >= 0.9);
    assert!(share(RoomKind::LivingRoom, "couch") >= 0.9);
    assert!(seen.contains_key(&RoomKind::Bedroom) && seen.contains_key(&RoomKind::Hallway));
}

#[test]
fn ground_truth_graph_is_symmetric_connected_and_walkable() {
    use world::nav::Body;
    let config = tiny_world();
    // Pairs (both ways) that only the round body walks: past a corner.
    let mut only_round = 0;
    for seed in 0..4 {
        let house = House::generate(seed, 0, &config);
        let vps = &house.viewpoints;
        assert!(vps.len() >= 4, "seed {seed}: {} viewpoints", vps.len());
        let pos: Vec<[f32; 2]> = vps
            .iter()
            .map(|v| [v.pose[3] as f32, v.pose[7] as f32])
            .collect();
        let adjacency: Vec<Vec<bool>> = vps.iter().map(|v| v.unobstructed.clone()).collect();
        let walks = |i: usize, j: usize, body| {
            world::nav::walkable(&house.storeys[0].obstacles, pos[i], pos[j], body)
        };
        for i in 0..vps.len() {
            assert!(!adjacency[i][i]);
            assert!(
                (vps[i].pose[11] - 1.5).abs() < 1e-9,
                "camera 1.5 m above the floor"
            );
            for j in 0..vps.len() {
                assert_eq!(adjacency[i][j], adjacency[j][i]);
                let d = ((pos[i][0] - pos[j][0]).powi(2) + (pos[i][1] - pos[j][1]).powi(2)).sqrt();
                if adjacency[i][j] {
                    assert!(d <= config.max_edge + 1e-4);
                    assert!(vps[i].visible[j], "an unobstructed pair is visible");
                }
                // Within reach, unobstructed is exactly the round body's walk; the grown
                // rectangles' walk, stricter, never passes where it does not.
                if i != j && d <= config.max_edge - 1e-4 {
                    let (round, grown) = (walks(i, j, Body::Round), walks(i, j, Body::Grown));
                    assert_eq!(adjacency[i][j], round, "seed {seed}: {i}-{j}");
                    assert!(round || !grown, "seed {seed}: {i}-{j}");
                    only_round += (round && !grown) as usize;
                }
            }
        }
        let comp = world::nav::components(&adjacency);
        assert!(
            comp.iter().all(|&c| c == 0),
            "seed {seed}: one connected component"
        );
        // Viewpoints stand on free floor, never inside furniture or walls.
        for p in &pos {
            assert!(
                !house.storeys[0].obstacles.iter().any(|o| o.contains(*p)),
                "viewpoint {p:?} inside an obstacle"
            );
        }
        // A straight line through a wall is never unobstructed: check every pair across each wall.
        for w in house.storeys[0].plan.walls.iter().filter(|w| w.z0 == 0.0) {
            for i in 0..vps.len() {
                for j in 0..vps.len() {
                    if adjacency[i][j] {
                        assert!(!w.rect.hits_segment(pos[i], pos[j]), "edge through a wall");
                    }
                }
            }
        }
    }
    assert!(
        only_round > 0,
        "no pair tells the round body from the grown rectangles"
    );
}

#[test]
fn the_same_seed_gives_the_same_house_and_pixels() {
    let config = tiny_world();
    let a = House::generate(11, 2, &config);
    let b = House::generate(11, 2, &config);
    assert_eq!(a.scan, b.scan);
    assert_eq!(
        matterport::format_connectivity(&a.viewpoints),
        matterport::format_connectivity(&b.viewpoints)
    );
    let v = &a.viewpoints[0];
    let ra = a.render_viewpoint(v, 32);
    let rb = b.render_viewpoint(v, 32);
    assert_eq!(ra.color, rb.color);
    assert_eq!(ra.ids, rb.ids);
    let c = House::generate(12, 2, &config);
    assert_ne!(a.scan, c.scan);
}

#[test]
fn looking_down_sees_the_floor_and_up_the_ceiling() {
    let house = House::generate(3, 0, &tiny_world());
    let v = &house.viewpoints[0];
    let r = house.render_viewpoint(v, 16);
    // The centre of face 5 (down) is the floor under the camera, face 0 (up) the ceiling: no objects,
    // and the ceiling is near white.
    let centre = 8 * 16 + 8;
    assert_eq!(r.ids[5][centre], 0);
    assert_eq!(r.ids[0][centre], 0);
    let up = r.color[0].get_pixel(8, 8).0;
    assert!(up.iter().all(|&c| c > 150), "ceiling {up:?}");
    // Textured surfaces: the side faces are not flat colour.
    let face = &r.color[3];
    let distinct: std::collections::HashSet<_> = face.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 40, "{} colours", distinct.len());
}

#[test]
fn written_scan_has_matterport_layout_and_coco_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_world();
    let house = House::generate(5, 0, &config);
    let summary =
        world::write_house(&house, dir.path(), &config, &wayfinder::progress::Silent).unwrap();
    let scans = ScansDir::new(dir.path());
    assert_eq!(scans.scans().unwrap(), vec![house.scan.clone()]);
    let vps = scans.viewpoints(&house.scan).unwrap();
    assert_eq!(vps.len(), house.viewpoints.len());
    assert_eq!(summary.viewpoints, vps.len());
    for v in &vps {
        let sky = wayfinder::views::Skybox::load(&scans, &house.scan, &v.image_id).unwrap();
        assert_eq!(sky.face_size(), config.face_size);
    }
    let coco: Dataset =
        wayfinder::io::read_json(&dir.path().join(&house.scan).join("views_coco.json")).unwrap();
    assert_eq!(coco.images.len(), vps.len() * 8);
    assert_eq!(coco.categories.len(), 43);
    assert!(
        coco.annotations.len() > vps.len(),
        "{} annotations",
        coco.annotations.len()
    );
    let images: HashMap<u64, &wayfinder::coco::Image> =
        coco.images.iter().map(|i| (i.id, i)).collect();
    for img in &coco.images {
        let path = dir
            .path()
            .join(&house.scan)
            .join("views")
            .join(&img.file_name);
        let decoded = image::open(&path).unwrap();
        assert_eq!(
            (decoded.width(), decoded.height()),
            (config.view_width, config.view_height)
        );
    }
    for a in &coco.annotations {
        let img = images[&a.image_id];
        let Segmentation::Rle {
            size,
            counts: RleCounts::Compressed(s),
        } = &a.segmentation
        else {
            panic!("compressed RLE expected");
        };
        assert_eq!(*size, [img.height, img.width]);
        let rle = Rle::from_compressed(s, size[0], size[1]).unwrap();
        assert_eq!(rle.area() as f64, a.area);
        assert_eq!(rle.bbox(), a.bbox);
        assert!(a.area >= config.min_area as f64);
        assert!((1..=43).contains(&a.category_id));
    }
    // Doors and windows are seen somewhere in the house.
    let classes: std::collections::HashSet<u32> =
        coco.annotations.iter().map(|a| a.category_id).collect();
    assert!(classes.contains(&wayfinder::classes::class_id("door-stuff").unwrap()));
    assert!(dir.path().join(&house.scan).join("floorplan.png").is_file());
    // Nothing staged is left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn shipped_config_is_the_default() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/world.json");
    let config: WorldConfig = wayfinder::io::read_json(&path).unwrap();
    assert_eq!(config, WorldConfig::default());
    assert!(config.validate().is_ok());
}

/// Checks a house of `n` storeys (drawn with `seed`): viewpoints on every storey, on its floor or
/// on a tread; one component; every edge that changes height along a flight (each end on it or at
/// its foot or head, never through a ceiling); no sight line through a floor away from its
/// stairwell; each flight annotated as the thesis's `stairs`.
fn check_storeys(house: &House, n: usize, seed: u64) {
    assert_eq!(
        (house.storeys.len(), house.stairs.len()),
        (n, n - 1),
        "seed {seed}"
    );
    let vps = &house.viewpoints;
    let storey = &house.viewpoint_storeys;
    for k in 0..n {
        let count = storey.iter().filter(|&&s| s == k).count();
        assert!(count >= 3, "seed {seed}: {count} viewpoints on storey {k}");
    }
    let adjacency: Vec<Vec<bool>> = vps.iter().map(|v| v.unobstructed.clone()).collect();
    assert!(
        world::nav::components(&adjacency).iter().all(|&c| c == 0),
        "seed {seed}: one component"
    );
    let floor = |i: usize| vps[i].pose[11] - vps[i].height;
    let xy = |i: usize| [vps[i].pose[3] as f32, vps[i].pose[7] as f32];
    // The flight a viewpoint stands on (a stop on the stairs belongs to the storey it starts from).
    let flight_of = |i: usize| {
        house
            .stairs
            .iter()
            .find(|s| s.from == storey[i] && s.rect.contains(xy(i)))
    };
    let mut climbing = vec![0; n - 1];
    for i in 0..vps.len() {
        // The camera stands 1.5 m above the floor or tread under it.
        assert!((vps[i].height - 1.5).abs() < 1e-9);
        let f = floor(i) as f32;
        match flight_of(i) {
            Some(stair) => {
                assert!((f - stair.tread_height(xy(i))).abs() < 1e-4, "on its tread");
                assert!(f > stair.z0 && f < stair.z0 + stair.rise);
            }
            None => assert!(
                (f - house.storeys[storey[i]].z).abs() < 1e-4,
                "on its storey's floor"
            ),
        }
        for (j, _) in adjacency[i]
            .iter()
            .enumerate()
            .skip(i + 1)
            .filter(|(_, e)| **e)
        {
            let (fi, fj) = (floor(i), floor(j));
            if (fi - fj).abs() <= 0.01 {
                continue;
            }
            // Every edge that changes height runs along one flight: each end is on it or at its
            // foot or head, never from a floor through the ceiling.
            let lo = fi.min(fj) as f32;
            let stair = house
                .stairs
                .iter()
                .find(|s| lo >= s.z0 - 0.01 && lo < s.z0 + s.rise - 0.01)
                .unwrap_or_else(|| panic!("seed {seed}: a climb from {lo} on no flight"));
            climbing[stair.from] += 1;
            for e in [i, j] {
                let s = stair.progress(xy(e));
                let run = stair.rect.width().max(stair.rect.depth());
                assert!(
                    stair.rect.contains(xy(e)) || s.abs() < 1.0 || (s - run).abs() < 1.0,
                    "seed {seed}: an edge climbing from {:?} away from the flight",
                    xy(e)
                );
            }
            assert!((fi - fj).abs() < stair.rise as f64 + 0.01);
        }
    }
    assert!(
        climbing.iter().all(|&c| c >= 3),
        "seed {seed}: {climbing:?} edges climb each flight"
    );
    // Line of sight stops at floors: a camera never sees one on another storey through a floor
    // away from that floor's stairwell (the well of the flight arriving there).
    for i in 0..vps.len() {
        for j in 0..vps.len() {
            if storey[i] == storey[j] || !vps[i].visible[j] {
                continue;
            }
            let (a, b) = (&vps[i].pose, &vps[j].pose);
            let (za, zb) = (a[11] as f32, b[11] as f32);
            for stair in &house.stairs {
                // Where it crosses the floor the flight arrives at.
                let t = (stair.z0 + stair.rise - za) / (zb - za);
                let c = [
                    a[3] as f32 + t * (b[3] - a[3]) as f32,
                    a[7] as f32 + t * (b[7] - a[7]) as f32,
                ];
                assert!(
                    !(0.0..=1.0).contains(&t) || stair.rect.contains(c),
                    "seed {seed}: a sight line through the floor at {c:?}"
                );
            }
        }
    }
    // Each flight is annotated as the thesis's `stairs`.
    assert_eq!(
        house.objects.iter().filter(|o| o.class == "stairs").count(),
        n - 1
    );
}

#[test]
fn a_two_storey_house_is_one_component_through_its_stairs_never_through_a_floor() {
    let config = WorldConfig {
        storeys: 2,
        ..tiny_world()
    };
    for seed in 0..6 {
        check_storeys(&House::generate(seed, 0, &config), 2, seed);
    }
}

#[test]
fn the_spacing_setting_draws_the_viewpoints_of_a_house() {
    // The same plans with a wider grid: fewer viewpoints.
    let dense = tiny_world();
    let sparse = WorldConfig {
        spacing: 4.0,
        ..tiny_world()
    };
    for seed in 0..3 {
        let (a, b) = (
            House::generate(seed, 0, &dense),
            House::generate(seed, 0, &sparse),
        );
        assert!(
            b.viewpoints.len() < a.viewpoints.len(),
            "seed {seed}: {} viewpoints at 4 m, {} at 2.25 m",
            b.viewpoints.len(),
            a.viewpoints.len()
        );
    }
}

#[test]
fn bad_climb_and_spacing_limits_are_refused() {
    for (config, what) in [
        (
            WorldConfig {
                max_climb: Some(0.0),
                ..WorldConfig::default()
            },
            "max_climb",
        ),
        (
            WorldConfig {
                max_climb: Some(f32::INFINITY),
                ..WorldConfig::default()
            },
            "max_climb",
        ),
        (
            WorldConfig {
                spacing: f32::NAN,
                ..WorldConfig::default()
            },
            "spacing",
        ),
    ] {
        let e = config.validate().unwrap_err().to_string();
        assert!(e.contains(what), "{e}");
    }
    let limited = WorldConfig {
        max_climb: Some(1.2),
        ..WorldConfig::default()
    };
    assert!(limited.validate().is_ok());
}

#[test]
fn a_climb_limit_keeps_a_flights_edges_between_neighbouring_stops() {
    // At 5 m the ground truth reaches stops two apart on a flight (1.67 to 1.86 m up); with
    // `max_climb` 1.2 it joins only neighbouring ones (0.93 m), and the house stays one component.
    let long = WorldConfig {
        storeys: 2,
        max_edge: 5.0,
        max_climb: None,
        ..tiny_world()
    };
    let limited = WorldConfig {
        max_climb: Some(1.2),
        ..long.clone()
    };
    let largest_climb = |house: &House| -> f64 {
        let vps = &house.viewpoints;
        let mut top = 0.0f64;
        for (i, v) in vps.iter().enumerate() {
            for (j, w) in vps.iter().enumerate() {
                if v.unobstructed[j] && i != j {
                    top = top.max((v.pose[11] - w.pose[11]).abs());
                }
            }
        }
        top
    };
    let mut over = 0;
    for seed in 0..3 {
        let house = House::generate(seed, 0, &long);
        over += usize::from(largest_climb(&house) > 1.2);
        let house = House::generate(seed, 0, &limited);
        assert!(largest_climb(&house) <= 1.2, "seed {seed}");
        check_storeys(&house, 2, seed);
    }
    assert!(
        over > 0,
        "no house climbs more than 1.2 m without the limit"
    );
}

#[test]
fn a_three_storey_house_reaches_every_storey_through_its_two_flights() {
    // Plans of up to 8 rooms: the most the world draws, whose rooms are the smallest.
    let config = WorldConfig {
        storeys: 3,
        min_rooms: 5,
        max_rooms: 8,
        ..tiny_world()
    };
    for seed in 0..4 {
        let house = House::generate(seed, 1, &config);
        check_storeys(&house, 3, seed);
        // The upper flight starts on the middle storey, off the lower one's stairwell.
        let (lower, upper) = (&house.stairs[0], &house.stairs[1]);
        assert_eq!((lower.from, upper.from), (0, 1));
        assert!(!lower.rect.overlaps(&upper.rect), "seed {seed}");
    }
}

#[test]
fn one_storey_houses_are_unchanged_by_the_storeys_setting_and_upper_storeys_are_seeded() {
    let config = tiny_world();
    let a = House::generate(9, 1, &config);
    let b = House::generate(
        9,
        1,
        &WorldConfig {
            storeys: 1,
            ..tiny_world()
        },
    );
    assert_eq!(a.viewpoints.len(), b.viewpoints.len());
    let two = WorldConfig {
        storeys: 2,
        ..tiny_world()
    };
    let (c, d) = (House::generate(9, 1, &two), House::generate(9, 1, &two));
    let poses = |h: &House| h.viewpoints.iter().map(|v| v.pose).collect::<Vec<_>>();
    assert_eq!(
        poses(&c),
        poses(&d),
        "the same seed, the same house of storeys"
    );
    let v = &c.viewpoints[c.viewpoints.len() - 1];
    assert_eq!(c.render_viewpoint(v, 16).ids, d.render_viewpoint(v, 16).ids);
}

/// The Kolmogorov-Smirnov distance between the sample `xs` and the distribution whose
/// percentiles 0, 1, ..., 100 are `q` (its CDF linear between them).
fn ks_to_percentiles(xs: &mut [f64], q: &[f64]) -> f64 {
    let cdf = |x: f64| -> f64 {
        if x <= q[0] {
            return 0.0;
        }
        match q.windows(2).position(|w| x < w[1]) {
            Some(k) => {
                let span = q[k + 1] - q[k];
                let t = if span > 0.0 { (x - q[k]) / span } else { 1.0 };
                (k as f64 + t) / 100.0
            }
            None => 1.0,
        }
    };
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    xs.iter()
        .enumerate()
        .map(|(i, &x)| {
            let f = cdf(x);
            (f - i as f64 / n).abs().max(((i + 1) as f64 / n - f).abs())
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_default_world_draws_edge_lengths_and_spacing_like_the_real_graphs() {
    // 100 one-storey houses of the default settings (graphs only; the 20 of each seed of
    // scripts/reproduce/real_graphs.sh's grid) against the percentiles of the 90 real Matterport3D
    // graphs (tests/fixtures/real_graph_shape.json): the horizontal lengths of the edges and each
    // viewpoint's 3D distance to its nearest other one, by their Kolmogorov-Smirnov distance. The
    // defaults are 0.05 and 0.05 off; the short-edge world (3.5 m, 2.25 m apart) 0.15 and 0.10. One
    // seed's 20 houses alone vary: the nearest distances of seed 300's are 0.125 off.
    let real: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(crate::common::fixture("real_graph_shape.json")).unwrap(),
    )
    .unwrap();
    let percentiles = |key: &str| -> Vec<f64> {
        real[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    // The measures of `graph-stats` (`GraphShape`), which the fixture's script takes alike.
    let shape = |config: &WorldConfig| -> (f64, f64) {
        let mut graphs = wayfinder::mapper::eval::GraphShape::default();
        for (seed, index) in [100, 300, 500, 1100, 1300]
            .into_iter()
            .flat_map(|seed| (0..20).map(move |index| (seed, index)))
        {
            graphs.add(&House::generate(seed, index, config).viewpoints);
        }
        (
            ks_to_percentiles(
                &mut graphs.edge_lengths().to_vec(),
                &percentiles("edge_length_percentiles"),
            ),
            ks_to_percentiles(
                &mut graphs.nearest_spacings().to_vec(),
                &percentiles("nearest_viewpoint_percentiles"),
            ),
        )
    };
    let config = WorldConfig {
        views: false,
        face_size: 16,
        ..WorldConfig::default()
    };
    let (edges, spacing) = shape(&config);
    assert!(edges < 0.09, "edge lengths: KS {edges:.3}");
    assert!(spacing < 0.09, "nearest viewpoints: KS {spacing:.3}");
}
