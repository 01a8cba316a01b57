//! Measurements whose data are looked up by an id (a landmark's position by its number): the key
//! table's rules, each at its edge, and what a keyed stream does with keys it does not know or is
//! told to ignore.

mod common;

use common::{dir, good_log, keyed_replay, landmarks};
use estimator_core::nalgebra::Vector2;
use estimator_replay::KeyTable;
use estimator_replay::streams::MAX_KEYS;
use std::fmt::Write;

#[test]
fn a_key_table_holds_each_key_once_with_its_data_in_the_model_s_order() {
    let d = dir("keyed-table");
    // The file's columns in another order than the model's data (xa, ya).
    let t = landmarks(&d, "ya,landmark,xa\n2.0,7,1.0\n4.0,3,3.0\n").expect("reads");
    assert_eq!((t.len(), t.is_empty()), (2, false));
    assert_eq!(t.get(7), Some(&Vector2::new(1.0, 2.0)));
    assert_eq!(t.get(3), Some(&Vector2::new(3.0, 4.0)));
    assert_eq!(t.get(5), None);
    let all: Vec<(i64, Vector2<f64>)> = t.iter().map(|(k, v)| (k, *v)).collect();
    assert_eq!(all, [(3, Vector2::new(3.0, 4.0)), (7, Vector2::new(1.0, 2.0))]);

    // Built in code: a key is added once, a second insert changes nothing.
    let mut t = KeyTable::<2>::new();
    assert_eq!((t.len(), t.is_empty()), (0, true));
    assert!(t.insert(5, Vector2::new(1.0, 0.0)));
    assert!(!t.insert(5, Vector2::new(9.0, 9.0)));
    assert_eq!((t.len(), t.get(5)), (1, Some(&Vector2::new(1.0, 0.0))));
    // An ignored key holds no data.
    t.ignore(9);
    assert_eq!((t.len(), t.get(9)), (1, None));
}

#[test]
fn a_key_table_holds_at_most_max_keys() {
    let d = dir("keyed-max");
    let mut text = String::from("landmark,xa,ya\n");
    for k in 0..MAX_KEYS {
        writeln!(text, "{k},1,2").expect("write");
    }
    assert_eq!(landmarks(&d, &text).expect("exactly the most").len(), MAX_KEYS);
    writeln!(text, "{MAX_KEYS},1,2").expect("write");
    let e = landmarks(&d, &text).expect_err("one key too many").to_string();
    // The header is line 1, the keys from line 2: the one too many is on line MAX_KEYS + 2.
    assert!(e.contains(&format!("landmarks.csv:{}: more than {MAX_KEYS} keys", MAX_KEYS + 2)), "{e}");
}

#[test]
fn a_keyed_stream_counts_ignored_and_unknown_keys_apart_and_names_five_unknown() {
    let d = dir("keyed-stream");
    good_log(&d);
    // Landmark 7 at (5, 0) seen at 0.25 s and at 2.75 s; 9 ignored (another robot); 11 to 16
    // unknown, 11 twice.
    let ids = [7, 9, 11, 12, 11, 13, 14, 15, 16, 9, 7];
    let rows: String = ids
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let t = 0.25 * (1 + i) as f64;
            format!("{t},{id},{},0.0\n", 5.0 - 0.5 * t)
        })
        .collect();
    std::fs::write(d.join("keyed.csv"), format!("time,landmark,range,bearing\n{rows}")).expect("write");
    let mut keys = KeyTable::new();
    keys.insert(7, Vector2::new(5.0, 0.0));
    keys.ignore(9);
    let r = keyed_replay(&d, keys).expect("runs");
    let s = &r.streams[0];
    assert_eq!((s.rows, s.accepted, s.ignored_keys, s.unknown_keys), (11, 2, 2, 7));
    assert_eq!(s.unknown_examples, [11, 12, 13, 14, 15]);

    // A table that only ignores keys is allowed: every sighting is of another robot.
    let mut others = KeyTable::new();
    for id in ids {
        others.ignore(id);
    }
    let r = keyed_replay(&d, others).expect("runs");
    assert_eq!((r.streams[0].accepted, r.streams[0].ignored_keys), (0, 11));
    // One that holds nothing at all is an error.
    let e = keyed_replay(&d, KeyTable::new()).expect_err("empty").to_string();
    assert!(e.contains("the table its `landmark` column looks up is empty"), "{e}");
}
