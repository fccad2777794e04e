"""Every document visclab keeps on disk, as pure typed records: the bottom of the house.

* :mod:`~visclab.formats.protocol`: a recording protocol, with its QA limits
  (:mod:`~visclab.formats.qa_limits`) and simulated faults (:mod:`~visclab.formats.sim_faults`);
* :mod:`~visclab.formats.session_record`: a session's ``session.json``;
* :mod:`~visclab.formats.log_schema`: the records of an episode log;
* :mod:`~visclab.formats.qa_record`: an episode's QA result;
* :mod:`~visclab.formats.build_config`: a dataset build's processing config;
* :mod:`~visclab.formats.dataset_manifest`: a dataset's ``manifest.json``;
* :mod:`~visclab.formats.run_config`: a run's ``config.json``;
* :mod:`~visclab.formats.train_state`: an interrupted training's ``train-state-*.json``;
* :mod:`~visclab.formats.range_verdict`: a training-range verdict as records and tables
  store it.

They share one strict base and one validation message (:mod:`~visclab.formats.base`) and
raise one :class:`~visclab.formats.errors.FormatError`. They import nothing of visclab's
stages, so every stage can read every document.
"""
