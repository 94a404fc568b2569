//! The run id: one u64 per training run, the single name both sides use. Written as 16 lower-case
//! hex digits (the `runs/<name>/run_id` file, `sim-host serve --run-id`), it names the run's
//! iceoryx2 services (`cma/<hex>/up`, `cma/<hex>/down`), and the number itself is every
//! envelope's run id (docs/wire.md), so a sim started by hand on a trainer's run id talks to it.

/// The written form: 16 lower-case hex digits.
pub fn format(id: u64) -> String {
    format!("{id:016x}")
}

/// Reads the written form: 1 to 16 hex digits (either case), surrounding white space ignored.
pub fn parse(s: &str) -> Result<u64, String> {
    let t = s.trim();
    if t.is_empty() || t.len() > 16 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "{t:?} is not a run id: expected 1 to 16 hex digits, as in runs/<name>/run_id"
        ));
    }
    u64::from_str_radix(t, 16).map_err(|e| format!("{t:?}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_form_round_trips_and_rejects_the_rest() {
        for id in [0u64, 1, 0x2a, 0xdead_beef_0000_0001, u64::MAX] {
            assert_eq!(parse(&format(id)), Ok(id));
        }
        assert_eq!(format(0x2a), "000000000000002a");
        assert_eq!(parse(" 2A\n"), Ok(0x2a));
        for bad in ["", "  ", "0x2a", "12345678901234567", "run-a", "-1", "1 2"] {
            assert!(parse(bad).is_err(), "{bad:?}");
        }
    }
}
