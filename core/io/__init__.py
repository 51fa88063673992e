"""File input and output by the contract's rules (INTERFACES.md): CSV/JSON readers and writers, the bad-input error, progress."""
