"""Views: what people look at: figures of runs, animations and the one-file HTML report.

Holds the run figures (:mod:`~zmpguard.runtime.views.plots`, ``constraint_plots``,
``spatial_plots``, ``validate_plots``, the shared helpers ``figures``), the animation
(``animate``), the report (``report``, ``report_spatial``) and what a saved run says about
itself (``runinfo``, ``polygon_run``). Every plot function takes ``ax=`` (or ``fig=``) and
returns its figure; nothing here shows a figure or picks a backend. May import the base,
``loading``, ``setup``, ``running`` and ``contact``.
"""
