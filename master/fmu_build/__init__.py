"""Building the four FMUs with pythonfmu, the binary patches, and the generated variable docs."""
