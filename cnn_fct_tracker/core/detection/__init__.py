# SPDX-License-Identifier: Apache-2.0
"""Detection: Otsu segmentation, the detector backends (CNN + SVM, ONNX, Darknet, HOG), their routing and models."""
