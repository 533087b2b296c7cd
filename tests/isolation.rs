//! Two systems on one machine, in different namespaces, do not see each other.

use std::time::Duration;

use system_tests::*;

fn in_process_i(law: &str, seconds: f64) -> [f64; 2] {
    in_process(law, seconds).metrics.i()
}

#[test]
fn two_systems_in_different_namespaces_side_by_side_each_reproduce_their_own_in_process_i1_bit_for_bit(
) {
    let mut a = Run::new("iso-a", "lockstep", 3.0, "ct-nominal").start();
    let mut b = Run::new("iso-b", "lockstep", 3.0, "pd").start();
    assert_ne!(a.ns, b.ns);
    a.finish(Duration::from_secs(90));
    b.finish(Duration::from_secs(90));
    for (sys, law) in [(&a, "ct-nominal"), (&b, "pd")] {
        let s = sys.controller_summary();
        let i = in_process_i(law, 3.0);
        println!(
            "{law} in {}: I1 {} I2 {} (in-process {} {})",
            sys.ns,
            f(&s, "i1"),
            f(&s, "i2"),
            i[0],
            i[1]
        );
        assert_eq!(s["ticks"].as_u64().unwrap(), 3000, "{s}");
        assert_eq!(f(&s, "i1").to_bits(), i[0].to_bits(), "{law}: {s}");
        assert_eq!(f(&s, "i2").to_bits(), i[1].to_bits(), "{law}: {s}");
        let p = sys.json("plant.json");
        // Nothing of the other system reached this plant.
        assert_eq!(p["rejected_messages"].as_u64().unwrap(), 0, "{p}");
        assert_eq!(p["accepted_commands"].as_u64().unwrap(), 3000, "{p}");
        assert_eq!(s["rejected_messages"].as_u64().unwrap(), 0, "{s}");
    }
    // The two laws differ, so seeing each other's torques could not go unnoticed.
    assert_ne!(
        f(&a.controller_summary(), "i1").to_bits(),
        f(&b.controller_summary(), "i1").to_bits()
    );
}
