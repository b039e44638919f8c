"""Command-line programs of hosc."""
