"""navjax outside navjax: the Gymnasium face and ONNX export."""
