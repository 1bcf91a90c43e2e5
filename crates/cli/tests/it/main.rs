//! Integration tests of the `nullspace` command.
