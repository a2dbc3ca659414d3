"""SQLite stores under the state directory (prices, day-ahead prices, the decision ledger),
and the directory itself: its checks and the single-instance lock. See docs/ARCHITECTURE.md."""
