//! The thesis's 43 object classes (Appendix A: a subset of COCO 2017 things and COCO-stuff), in the
//! thesis's order. Category id `i + 1` is `CLASSES[i]`; id 0 is the detector's background.

/// The 43 class names, exactly as Appendix A spells them.
pub const CLASSES: [&str; 43] = [
    "bottle",
    "wine glass",
    "cup",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "chair",
    "couch",
    "potted plant",
    "bed",
    "dining table",
    "toilet",
    "tv",
    "laptop",
    "mouse",
    "remote",
    "keyboard",
    "cell phone",
    "microwave",
    "oven",
    "toaster",
    "sink",
    "refrigerator",
    "book",
    "clock",
    "vase",
    "scissors",
    "teddy bear",
    "hair drier",
    "toothbrush",
    "cabinet",
    "counter",
    "cupboard",
    "desk-stuff",
    "door-stuff",
    "furniture-other",
    "mirror-stuff",
    "shelf",
    "stairs",
    "table",
    "window-blind",
    "window-other",
];

/// COCO supercategory of each class (things after COCO 2017, stuff after COCO-stuff).
pub fn supercategory(name: &str) -> &'static str {
    match name {
        "bottle" | "wine glass" | "cup" | "fork" | "knife" | "spoon" | "bowl" => "kitchen",
        "chair" | "couch" | "potted plant" | "bed" | "dining table" | "toilet" => "furniture",
        "tv" | "laptop" | "mouse" | "remote" | "keyboard" | "cell phone" => "electronic",
        "microwave" | "oven" | "toaster" | "sink" | "refrigerator" => "appliance",
        "book" | "clock" | "vase" | "scissors" | "teddy bear" | "hair drier" | "toothbrush" => {
            "indoor"
        }
        "window-blind" | "window-other" => "window",
        _ => "furniture-stuff",
    }
}

/// The category id (1-based) of a class name.
pub fn class_id(name: &str) -> Option<u32> {
    CLASSES
        .iter()
        .position(|c| *c == name)
        .map(|i| i as u32 + 1)
}

/// The class name of a category id (1-based).
pub fn class_name(id: u32) -> Option<&'static str> {
    CLASSES.get((id as usize).checked_sub(1)?).copied()
}

/// The words an instruction uses for a class: the COCO-stuff names without their suffixes
/// ("door-stuff" is a door, "window-other" a window) and a few plainer names ("potted plant" is a
/// plant), as R2R's instructions say them.
pub fn spoken_name(id: u32) -> Option<&'static str> {
    let name = class_name(id)?;
    Some(match name {
        "desk-stuff" => "desk",
        "door-stuff" => "door",
        "furniture-other" => "furniture",
        "mirror-stuff" => "mirror",
        "window-blind" => "blinds",
        "window-other" => "window",
        "potted plant" => "plant",
        "cell phone" => "phone",
        "hair drier" => "hair dryer",
        other => other,
    })
}

/// The class ids whose spoken names (all their words, in order) a tokenised sentence contains. A
/// name's words are one mention: "the dining table" names a dining table, not also a table (longer
/// names are matched first and their words taken).
pub fn named_classes<S: AsRef<str>>(sentence: &[S]) -> Vec<u32> {
    let mut names: Vec<(u32, Vec<&str>)> = (1..=CLASSES.len() as u32)
        .filter_map(|id| Some((id, spoken_name(id)?.split_whitespace().collect())))
        .collect();
    // Longest first; a stable sort keeps the class order among names of one length.
    names.sort_by_key(|(_, words)| std::cmp::Reverse(words.len()));
    let mut taken = vec![false; sentence.len()];
    let mut found = Vec::new();
    for (id, words) in &names {
        let mut named = false;
        for start in 0..(sentence.len() + 1).saturating_sub(words.len()) {
            let span = start..start + words.len();
            if !taken[span.clone()].iter().any(|&t| t)
                && sentence[span.clone()]
                    .iter()
                    .zip(words)
                    .all(|(a, b)| a.as_ref() == *b)
            {
                taken[span].iter_mut().for_each(|t| *t = true);
                named = true;
            }
        }
        if named {
            found.push(*id);
        }
    }
    found.sort_unstable();
    found
}

#[cfg(test)]
mod spoken_tests {
    use super::*;

    #[test]
    fn spoken_names_drop_the_stuff_suffixes() {
        assert_eq!(spoken_name(class_id("door-stuff").unwrap()), Some("door"));
        assert_eq!(
            spoken_name(class_id("window-other").unwrap()),
            Some("window")
        );
        assert_eq!(spoken_name(class_id("couch").unwrap()), Some("couch"));
        assert_eq!(spoken_name(0), None);
        assert!((1..=43).all(|i| !spoken_name(i).unwrap().contains('-')));
    }

    #[test]
    fn classes_are_named_by_all_their_words() {
        let words = |s: &str| -> Vec<String> { s.split_whitespace().map(String::from).collect() };
        let id = |name: &str| {
            (1..=CLASSES.len() as u32)
                .find(|&c| spoken_name(c) == Some(name))
                .unwrap()
        };
        let found = named_classes(&words("walk past the chair and stop at the dining table"));
        assert!(found.contains(&id("chair")), "{found:?}");
        assert!(found.contains(&id("dining table")), "{found:?}");
        assert!(!named_classes(&words("stop at the dining")).contains(&id("dining table")));
        // "dining table" is one mention, not also a table; a table of its own is.
        assert!(!found.contains(&id("table")), "{found:?}");
        let both = named_classes(&words("pass the table and stop at the dining table"));
        assert!(both.contains(&id("table")) && both.contains(&id("dining table")));
        assert_eq!(
            named_classes(&words("the dining table then the table")),
            named_classes(&words("the table then the dining table"))
        );
    }
}
