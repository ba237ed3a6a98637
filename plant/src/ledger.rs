//! The realtime loop's books on its commands, as a pure state machine: each
//! sample's answer is *on time* (in before the deadline), *late* (after the
//! deadline but before the next tick) or *missing* (not before the next
//! tick) — exactly one of the three. The loop tells it what happened and
//! when; it never looks at a clock or a mailbox itself.

/// Where the answer to the open sample stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    Waiting,
    OnTime,
    Late,
}

/// The three counts, and the open sample.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Ledger {
    pub on_time: u64,
    pub late: u64,
    pub missing: u64,
    open: Option<(u64, Open)>,
    /// Whether the open sample's deadline has passed.
    past_deadline: bool,
}

impl Ledger {
    /// Sample `n` goes out: the one before it is closed (missing, unless
    /// answered).
    pub fn publish(&mut self, n: u64) {
        self.close();
        self.open = Some((n, Open::Waiting));
        self.past_deadline = false;
    }

    /// The deadline of the open sample has passed.
    pub fn deadline_passed(&mut self) {
        self.past_deadline = true;
    }

    /// An answer to sample `seq` arrived. Only the open sample's first
    /// answer counts: an answer to an older sample comes after its next tick
    /// (it was counted missing when that tick closed it).
    pub fn answer(&mut self, seq: u64) {
        if let Some((n, state @ Open::Waiting)) = &mut self.open {
            if *n == seq {
                *state = if self.past_deadline { Open::Late } else { Open::OnTime };
            }
        }
    }

    /// The run is over: the last sample is closed as the next tick would.
    pub fn finish(&mut self) {
        self.close();
    }

    fn close(&mut self) {
        match self.open.take() {
            Some((_, Open::OnTime)) => self.on_time += 1,
            Some((_, Open::Late)) => self.late += 1,
            Some((_, Open::Waiting)) => self.missing += 1,
            None => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(l: &Ledger) -> (u64, u64, u64) {
        (l.on_time, l.late, l.missing)
    }

    #[test]
    fn each_sample_is_on_time_late_or_missing_once() {
        let mut l = Ledger::default();
        // 0: on time.
        l.publish(0);
        l.answer(0);
        l.deadline_passed();
        // 1: after its deadline, before tick 2: late.
        l.publish(1);
        l.deadline_passed();
        l.answer(1);
        // 2: never.
        l.publish(2);
        l.deadline_passed();
        // 3: its answer comes after tick 4 went out: missing; an answer twice
        // counts once.
        l.publish(3);
        l.deadline_passed();
        l.publish(4);
        l.answer(3);
        l.answer(4);
        l.answer(4);
        l.deadline_passed();
        assert_eq!(counts(&l), (1, 1, 2), "sample 4 is still open");
        l.finish();
        assert_eq!(counts(&l), (2, 1, 2));
    }

    #[test]
    fn late_and_missing_are_told_apart() {
        // Every other sample late, none missing: late ≠ missing.
        let mut l = Ledger::default();
        for n in 0..10 {
            l.publish(n);
            if n % 2 == 1 {
                l.deadline_passed();
            }
            l.answer(n);
            l.deadline_passed();
        }
        l.finish();
        assert_eq!(counts(&l), (5, 5, 0));
    }

    #[test]
    fn a_last_sample_without_answer_is_missing() {
        let mut l = Ledger::default();
        l.publish(0);
        l.finish();
        l.finish();
        assert_eq!(counts(&l), (0, 0, 1));
    }
}
