"""Building the component FMUs (pythonfmu FMI 2 and FMI 3) and their cross-check files."""
