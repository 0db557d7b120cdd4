"""Running pose methods: the :class:`~.predictor.Predictor` interface and its
:class:`~.predictor.Prediction`, the predictors of the learnt models, the ``medoid:`` /
``consensus:`` / ``mirrored:`` wrappers and the ``ensemble:`` of several predictors, the
consensus and uncertainty of K hypotheses, and the epipolar guidance of a velocity field."""
