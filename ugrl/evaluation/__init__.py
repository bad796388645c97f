"""The evaluation harness: peers side by side, every method under every simulated user.

One concern a module, each importing only modules before it in this list: ``schema`` (the
grid's config), ``factories`` (a method's learner, a column's user), ``backends`` (local
processes or Ray), ``statistics`` (means and intervals over seeds), ``plots`` and
``report`` (``report.md`` and its curves), ``runs`` (one run, the grid,
``run_evaluation``), ``cli`` (``ugrl evaluate`` and ``ugrl benchmark``).
:mod:`ugrl.evaluation.runs` says what one run measures.
"""
