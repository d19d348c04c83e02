"""Shipped tuning specifications (maglev tune) and the gains they produced."""
