"""The command line: every flag and recipe; nothing below this package parses arguments."""
