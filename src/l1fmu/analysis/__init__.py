"""The paper's experiments reproduced: runs, tables, claims and figures (``l1fmu report``)."""
