<?xml version="1.0" encoding="UTF-8"?>
<!-- StationReg project files (*.stationreg.json): JSON, recognised by name and by their "format" key. -->
<mime-info xmlns="http://www.freedesktop.org/standards/shared-mime-info">
  <mime-type type="application/x-stationreg-project">
    <comment>StationReg project</comment>
    <sub-class-of type="application/json"/>
    <generic-icon name="stationreg"/>
    <glob pattern="*.stationreg.json" weight="60"/>
    <magic priority="60">
      <match type="string" value="&quot;stationreg-project&quot;" offset="0:256"/>
    </magic>
  </mime-type>
</mime-info>
