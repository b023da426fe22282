"""The one home of the test helpers; test files import from here, never from each other.

- ``messages``: the input messages tests send (estimates, walking parameters,
  sequence-coded estimates);
- ``inprocess``: the node in-process with a probe node (``graph``);
- ``process``: the node as a process, the test side over DDS, helper processes;
- ``figures``: the reliability figures table and its saved report;
- ``domain``: the DDS domain of a test run (chosen free, kept by a lock);
- ``model``: static patterns for the model tests.

The helper processes themselves are ``test/helper_process.py``.
"""
