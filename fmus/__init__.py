"""FMI export: one generic adapter and the build command."""
