"""The paper's reference numbers (``paper_tables.csv``, a copy of ``sweeps/reference/paper_tables.csv``)
and the supplement's tables that the report writes."""

#: The supplement's tables that dofnerf-report writes and `make tables` runs (Table 1 is the dataset).
TABLES = (2, 3, 4, 5, 6)
