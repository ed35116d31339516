"""The wire contract between processes: key expressions, messages and their codec."""
