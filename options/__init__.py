"""Command-line options checked when they are parsed, shared by every `sli-*` command: errors
are one line and exit code 2, numbers are finite and within a stated range, output files are
known to be writable before any work starts. Standard library only, so that every package may
import it."""
