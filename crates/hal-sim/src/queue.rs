//! A fixed-capacity queue of delayed commands (the latency line of one servo).

use aplomb_hal::ServoCommand;

/// Commands waiting for their due step; capacity fixed at construction, never reallocated.
///
/// Due steps are strictly increasing; a second write due at the same step replaces the first.
/// With a delay of `L` steps at most `L + 1` distinct due steps are ever pending.
#[derive(Clone, Debug)]
pub(crate) struct CommandQueue {
    entries: Vec<(u64, ServoCommand)>,
    head: usize,
    len: usize,
}

impl CommandQueue {
    /// A queue for a delay of `delay_steps` internal steps.
    pub(crate) fn new(delay_steps: u64) -> Self {
        let capacity = delay_steps as usize + 1;
        Self { entries: vec![(0, ServoCommand::default()); capacity], head: 0, len: 0 }
    }

    /// Queues `command` due at step `due`; a full queue drops its oldest entry.
    pub(crate) fn push(&mut self, due: u64, command: ServoCommand) {
        let capacity = self.entries.len();
        if self.len > 0 {
            let last = (self.head + self.len - 1) % capacity;
            if self.entries[last].0 == due {
                self.entries[last].1 = command;
                return;
            }
        }
        if self.len == capacity {
            self.head = (self.head + 1) % capacity;
            self.len -= 1;
        }
        let tail = (self.head + self.len) % capacity;
        self.entries[tail] = (due, command);
        self.len += 1;
    }

    /// Removes and returns the oldest command due at or before `step`.
    pub(crate) fn pop_due(&mut self, step: u64) -> Option<ServoCommand> {
        if self.len == 0 || self.entries[self.head].0 > step {
            return None;
        }
        let command = self.entries[self.head].1;
        self.head = (self.head + 1) % self.entries.len();
        self.len -= 1;
        Some(command)
    }

    /// Drops every pending command.
    pub(crate) fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_come_out_at_their_due_step_and_in_order() {
        let mut queue = CommandQueue::new(2);
        queue.push(3, ServoCommand::position(1.0));
        queue.push(3, ServoCommand::position(2.0)); // replaces
        queue.push(4, ServoCommand::position(3.0));
        assert_eq!(queue.pop_due(2), None);
        assert_eq!(queue.pop_due(3), Some(ServoCommand::position(2.0)));
        assert_eq!(queue.pop_due(3), None);
        queue.push(5, ServoCommand::position(4.0));
        queue.push(6, ServoCommand::position(5.0));
        assert_eq!(queue.pop_due(6), Some(ServoCommand::position(3.0)));
        assert_eq!(queue.pop_due(6), Some(ServoCommand::position(4.0)));
        assert_eq!(queue.pop_due(6), Some(ServoCommand::position(5.0)));
        assert_eq!(queue.pop_due(100), None);
    }
}
