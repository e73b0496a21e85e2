"""The household domain's benchmark: `aogplan bench` (run), its report and charts, the
paper's tables to compare with."""
