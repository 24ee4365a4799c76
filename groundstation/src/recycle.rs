//! [`emptied`]: a vector's allocation kept across uses whose items borrow something short-lived
//! (a decision step's views of the fleet's observations, a system call's slices of the
//! outbox's bytes), so the steady state allocates nothing for them.

/// `v` emptied, its allocation kept for items of type `U`: typically `T` with a borrow's
/// lifetime forgotten, to be refilled next time with borrows of that time. Collecting a
/// vector's own iterator into a vector of a type of the same size and alignment reuses the
/// buffer (std's in-place collection); otherwise the result is a fresh, unallocated vector.
pub fn emptied<T, U>(mut v: Vec<T>) -> Vec<U> {
    v.clear();
    v.into_iter().filter_map(|_| None).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_buffer_is_kept_for_borrows_of_another_time() {
        let mut kept: Vec<&'static str> = Vec::with_capacity(64);
        let before = kept.as_ptr();
        for round in 0..3 {
            let owned: Vec<String> = (0..40).map(|i| format!("{round}-{i}")).collect();
            let mut lent: Vec<&str> = emptied(std::mem::take(&mut kept));
            lent.extend(owned.iter().map(String::as_str));
            assert_eq!(lent.len(), 40);
            assert_eq!(lent[39], format!("{round}-39"));
            kept = emptied(lent);
            assert!(kept.is_empty());
            assert!(kept.capacity() >= 64);
            assert_eq!(
                kept.as_ptr(),
                before,
                "round {round}: the allocation was kept"
            );
        }
    }
}
