//! The traversal stack.

use std::mem::MaybeUninit;

/// A traversal stack on the machine stack, spilling to the heap only for very deep trees.
/// Entries in `spill` always lie above those in `fixed` (it fills only once `fixed` is
/// full, and empties before `fixed` is popped), so the order is last in, first out.
pub struct Stack<T> {
    /// Uninitialised past `len`: a ray's traversal should not pay for clearing it.
    fixed: [MaybeUninit<T>; 64],
    len: usize,
    spill: Vec<T>,
}

impl<T: Copy> Stack<T> {
    pub fn new() -> Stack<T> {
        Stack {
            fixed: [const { MaybeUninit::uninit() }; 64],
            len: 0,
            spill: Vec::new(),
        }
    }
    #[inline]
    pub fn push(&mut self, x: T) {
        if self.len < self.fixed.len() {
            self.fixed[self.len].write(x);
            self.len += 1;
        } else {
            self.spill.push(x);
        }
    }
    /// Empties the stack, keeping its storage.
    #[inline]
    pub fn clear(&mut self) {
        self.len = 0;
        self.spill.clear();
    }
    #[inline]
    pub fn pop(&mut self) -> Option<T> {
        if let Some(x) = self.spill.pop() {
            return Some(x);
        }
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        // SAFETY: every entry below the old `len` was written by `push`.
        Some(unsafe { self.fixed[self.len].assume_init() })
    }
}

impl<T: Copy> Default for Stack<T> {
    fn default() -> Stack<T> {
        Stack::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stack_is_last_in_first_out_and_spills_only_past_its_fixed_part() {
        let mut s: Stack<u32> = Stack::new();
        assert_eq!(s.pop(), None);
        for i in 0..64 {
            s.push(i);
        }
        assert!(s.spill.is_empty(), "64 entries fit on the machine stack");
        for i in 64..200 {
            s.push(i);
        }
        assert_eq!(s.spill.len(), 136);
        for i in (0..200).rev() {
            assert_eq!(s.pop(), Some(i));
        }
        assert_eq!(s.pop(), None);
    }

    #[test]
    fn a_cleared_stack_is_empty_with_or_without_a_spill() {
        let mut s: Stack<u32> = Stack::new();
        for i in 0..100 {
            s.push(i);
        }
        s.clear();
        assert_eq!(s.pop(), None);
        s.push(7);
        s.clear();
        assert_eq!(s.pop(), None);
    }
}
