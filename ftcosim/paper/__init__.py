"""The paper's reproduction: Table 2, figures, feasibility, accuracy, monolithic reference."""
