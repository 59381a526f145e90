"""Code generation: controllers of a cell written as C or Structured Text sources from its plan."""
