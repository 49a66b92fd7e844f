#pragma once
// Registration report: one self-contained HTML file (images embedded as base64 JPEG, charts as
// inline SVG, no network) that a person can read and sign off, and the same figures as CSV beside it
// (<stem>.csv: one row per pair; <stem>.loops.csv: one row per loop).
#include <string>

#include "core/pipeline/pipeline.h"

namespace stationreg {

struct ReportOptions {
  int max_match_lines = 400;   // matches drawn per pair (inliers first)
  int max_image_width = 1400;  // side-by-side match image, pixels
  int jpeg_quality = 85;
  void Check() const;
};

// `session` holds the stations' photos and planes (as registered); `options` the options used.
void WriteReport(const std::string& html_path, const Session& session, const ProjectResult& result,
                 const PipelineOptions& options, const ReportOptions& report_options = {});

// The HTML text and the CSV texts, for callers that store them elsewhere.
std::string ReportHtml(const Session& session, const ProjectResult& result, const PipelineOptions& options,
                       const ReportOptions& report_options = {});
std::string ReportPairsCsv(const ProjectResult& result);
std::string ReportLoopsCsv(const ProjectResult& result);

}  // namespace stationreg
