"""Safety layer of safenav (CBF-QP filter, NMPC, enumeration): not built yet, see issue 4."""
