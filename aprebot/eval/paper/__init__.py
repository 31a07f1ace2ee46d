"""The paper's tables: rows, statistics and figures."""
